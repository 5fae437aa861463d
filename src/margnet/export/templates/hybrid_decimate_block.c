    /* block mean over MARGNET_HYBRID_DECIMATION raw samples (features.decimate, method 'block') */
    for (int k = 0; k < MARGNET_HYBRID_N_RAW; ++k) {
        s->sum[k] += raw[k];
    }
    if (++s->count < MARGNET_HYBRID_DECIMATION) {
        return flags;
    }
    s->count = 0;
    for (int k = 0; k < MARGNET_HYBRID_N_RAW; ++k) {
        dec[k] = s->sum[k] / (float)MARGNET_HYBRID_DECIMATION;
        s->sum[k] = 0.0f;
    }
