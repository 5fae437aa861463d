    /* no decimation (raw rate = NN rate) */
    for (int k = 0; k < MARGNET_HYBRID_N_RAW; ++k) {
        dec[k] = raw[k];
    }
