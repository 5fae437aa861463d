/* CFNN residual (nn.hybrid.derive / combine): inputs [a0, EMA bank, body z axis in the world (R e_z),
 * world-frame gyro R w, its 1-s EMA of |R w|, IMUf, other filters' accelerations minus the base's],
 * standardised, through margnet_forward (margnet_model.c), times the output gain */
static void hyb_cfnn_start(margnet_hybrid_state *s, float R[3][3], const float gyr[3])
{
    for (int i = 0; i < 3; ++i) {
        s->wg_lp[i] = fabsf(R[i][0] * gyr[0] + R[i][1] * gyr[1] + R[i][2] * gyr[2]);
    }
}

static void hyb_cfnn_inputs(margnet_hybrid_state *s, float R[3][3], const float gyr[3], const float a0[3],
                            float x[MARGNET_N_IN])
{
    for (int j = 0; j < 3; ++j) {
        x[j] = a0[j];
    }
    for (int t = 0; t < MARGNET_HYBRID_N_TAU; ++t) {
        for (int j = 0; j < 3; ++j) {
            x[3 + 3 * t + j] = s->ema[t][j];
        }
    }
    for (int i = 0; i < 3; ++i) {
        float wg = R[i][0] * gyr[0] + R[i][1] * gyr[1] + R[i][2] * gyr[2];
        s->wg_lp[i] += hyb_wg_a * (fabsf(wg) - s->wg_lp[i]);
        x[HYB_X_ZB + i] = R[i][2];
        x[HYB_X_ZB + 3 + i] = wg;
        x[HYB_X_ZB + 6 + i] = s->wg_lp[i];
    }
}

static void hyb_standardise(float x[MARGNET_N_IN])
{
    for (int i = 0; i < MARGNET_N_IN; ++i) {
        x[i] = (x[i] - hyb_nn_mu[i]) * hyb_nn_inv_sd[i];
    }
}

static void hyb_cfnn_add(const float y[3], float out[3])
{
    for (int j = 0; j < 3; ++j) {
        out[j] += hyb_gain * y[j];
    }
}

static void hyb_cfnn_stage(margnet_hybrid_state *s, float R[3][3], const float gyr[3], const float a0[3],
                           float x[MARGNET_N_IN], float out[3])
{
    float y[3];
    if (s->k == 0) {
        hyb_cfnn_start(s, R, gyr);
    }
    hyb_cfnn_inputs(s, R, gyr, a0, x);
    hyb_standardise(x);
    margnet_forward(x, y);
    hyb_cfnn_add(y, out);
}

