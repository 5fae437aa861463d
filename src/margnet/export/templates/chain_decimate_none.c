    /* no decimation (raw rate = NN rate) */
    for (int k = 0; k < 9; ++k) {
        dec[k] = raw[k];
    }
