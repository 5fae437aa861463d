    /* causal Butterworth, direct form II transposed as scipy's sosfilt, its state started as if the
     * first sample x0 had always been there (features.decimate, method 'butter'). It filters x - x0
     * (unit DC gain: y = x0 + H(x - x0)), whose start state is zero: float32 rounding then scales
     * with the signal's variation, not with offsets such as gravity or the Earth field */
    if (!s->started) {
        for (int k = 0; k < ${n_raw}; ++k) {
            s->x0[k] = raw[k];
            for (int i = 0; i < ${sections}; ++i) {
                s->z[k][i][0] = 0.0f;
                s->z[k][i][1] = 0.0f;
            }
        }
        s->started = 1;
    }
    for (int k = 0; k < ${n_raw}; ++k) {
        float v = raw[k] - s->x0[k];
        for (int i = 0; i < ${sections}; ++i) {
            float y = aa_sos[i][0] * v + s->z[k][i][0];
            s->z[k][i][0] = aa_sos[i][1] * v - aa_sos[i][4] * y + s->z[k][i][1];
            s->z[k][i][1] = aa_sos[i][2] * v - aa_sos[i][5] * y;
            v = y;
        }
        dec[k] = v + s->x0[k];
    }
    if (++s->count < ${decimation}) {
        return flags;
    }
    s->count = 0;
