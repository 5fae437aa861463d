    /* the barometer relative to its first finite sample: float32 keeps its resolution at any altitude
     * (the Kalman filter below is shift-invariant in z, so the output is unchanged) */
    if (!s->baro_ref_set && isfinite(baro_m)) {
        s->baro_ref = baro_m;
        s->baro_ref_set = 1;
    }
    raw[9] = baro_m - s->baro_ref;
