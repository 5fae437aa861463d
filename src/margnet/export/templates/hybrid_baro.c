/* barometric Z (features.bias.baro_kalman_z): Kalman filter on [z, v_z, b_z], z relative to the first
 * barometer sample; it predicts with the previous sample's vertical acceleration, then corrects with the
 * barometer. P0 = diag(sigma_baro^2, 0.01, 0.05); Q diagonal as in Python */
static void hyb_baro_start(margnet_hybrid_state *s, float z)
{
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            s->kP[i][j] = 0.0f;
        }
    }
    s->kx[0] = z;
    s->kx[1] = 0.0f;
    s->kx[2] = 0.0f;
    s->kP[0][0] = hyb_baro_r;
    s->kP[1][1] = 0.01f;
    s->kP[2][2] = 0.05f;
    s->kv_prev = 0.0f;
    s->ku_prev = 0.0f;
    s->kc_lp = 0.0f;
}

static void hyb_baro_predict(margnet_hybrid_state *s)
{
    float FP[3][3];
    float y0 = s->kx[0] + hyb_dt * s->kx[1] - hyb_hdt2 * s->kx[2] + hyb_hdt2 * s->ku_prev;
    float y1 = s->kx[1] - hyb_dt * s->kx[2] + hyb_dt * s->ku_prev;
    s->kx[0] = y0;
    s->kx[1] = y1;
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            FP[i][j] = hyb_baro_F[i][0] * s->kP[0][j] + hyb_baro_F[i][1] * s->kP[1][j]
                       + hyb_baro_F[i][2] * s->kP[2][j];
        }
    }
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            s->kP[i][j] = FP[i][0] * hyb_baro_F[j][0] + FP[i][1] * hyb_baro_F[j][1] + FP[i][2] * hyb_baro_F[j][2];
        }
    }
    for (int i = 0; i < 3; ++i) {
        s->kP[i][i] += hyb_baro_Q[i];
    }
}

static void hyb_baro_update(margnet_hybrid_state *s, float z)
{
    float g[3], row[3];
    float sv = s->kP[0][0] + hyb_baro_r;
    float innov = z - s->kx[0];
    for (int i = 0; i < 3; ++i) {
        g[i] = s->kP[i][0] / sv;
        row[i] = s->kP[0][i];
    }
    for (int i = 0; i < 3; ++i) {
        s->kx[i] += g[i] * innov;
    }
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) {
            s->kP[i][j] -= g[i] * row[j];
        }
    }
}

${output}
