    {
        static margnet_state s;
        long nr = n * ${decimation};
        for (int r = 0; r < reps; ++r) {
            double t0;
            margnet_init(&s);
            t0 = now_ns();
            for (long i = 0; i < nr; ++i) {
                const float *v = raw_samples[i % ${n_raw}];
                if (margnet_step(&s, v, v + 3, v + 6, out) & MARGNET_NEW) {
                    sink += out[0];
                }
            }
            t[r] = (now_ns() - t0) / (double)nr;
        }
        report("chain_raw_ns", t, reps);
        printf("state_bytes %lu\n", (unsigned long)sizeof(margnet_state));
    }
