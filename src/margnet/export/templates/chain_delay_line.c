    /* delay line, newest first; before the first sample that sample repeats (models.delay_embed) */
    for (int t = ${last_tap}; t > 0; --t) {
        for (int k = 0; k < MARGNET_N_CH; ++k) {
            s->hist[t][k] = s->hist_n > 0 ? s->hist[t - 1][k] : x[k];
        }
    }
    for (int k = 0; k < MARGNET_N_CH; ++k) {
        s->hist[0][k] = x[k];
    }
    s->hist_n = 1;
    for (int t = 0; t < MARGNET_N_TAPS; ++t) {
        for (int k = 0; k < MARGNET_N_CH; ++k) {
            s->in[t * MARGNET_N_CH + k] = s->hist[tap_delay[t]][k];
        }
    }
