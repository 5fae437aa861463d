/* linear path (nn.hybrid.combine, ema_bank): per axis j, a0_j + W_j . [a0_j, EMA_tau1(a0_j), ...],
 * the EMAs (features.bias.lowpass) started at the first sample */
static void hyb_ema_start(margnet_hybrid_state *s, const float a0[3])
{
    for (int t = 0; t < MARGNET_HYBRID_N_TAU; ++t) {
        for (int j = 0; j < 3; ++j) {
            s->ema[t][j] = a0[j];
        }
    }
}

static void hyb_ema(margnet_hybrid_state *s, const float a0[3])
{
    for (int t = 0; t < MARGNET_HYBRID_N_TAU; ++t) {
        for (int j = 0; j < 3; ++j) {
            s->ema[t][j] += hyb_ema_a[t] * (a0[j] - s->ema[t][j]);
        }
    }
}

static void hyb_linear(const margnet_hybrid_state *s, const float a0[3], float out[3])
{
    for (int j = 0; j < 3; ++j) {
        float c = hyb_lin_w[j][0] * a0[j];
        for (int t = 0; t < MARGNET_HYBRID_N_TAU; ++t) {
            c += hyb_lin_w[j][1 + t] * s->ema[t][j];
        }
        out[j] = a0[j] + c;
    }
}

static void hyb_linear_stage(margnet_hybrid_state *s, const float a0[3], float out[3])
{
    if (s->k == 0) {
        hyb_ema_start(s, a0);
    }
    hyb_ema(s, a0);
    hyb_linear(s, a0, out);
}

