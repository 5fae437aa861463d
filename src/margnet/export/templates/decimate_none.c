    /* no decimation (raw rate = NN rate) */
    for (int k = 0; k < ${n_raw}; ++k) {
        dec[k] = raw[k];
    }
