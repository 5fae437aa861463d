    /* block mean over MARGNET_DECIMATION raw samples (features.decimate, method 'block') */
    for (int k = 0; k < 9; ++k) {
        s->sum[k] += raw[k];
    }
    if (++s->count < MARGNET_DECIMATION) {
        return flags;
    }
    s->count = 0;
    for (int k = 0; k < 9; ++k) {
        dec[k] = s->sum[k] / (float)MARGNET_DECIMATION;
        s->sum[k] = 0.0f;
    }
