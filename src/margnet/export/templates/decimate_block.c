    /* block mean over ${decimation} raw samples (features.decimate, method 'block') */
    for (int k = 0; k < ${n_raw}; ++k) {
        s->sum[k] += raw[k];
    }
    if (++s->count < ${decimation}) {
        return flags;
    }
    s->count = 0;
    for (int k = 0; k < ${n_raw}; ++k) {
        dec[k] = s->sum[k] / (float)${decimation};
        s->sum[k] = 0.0f;
    }
