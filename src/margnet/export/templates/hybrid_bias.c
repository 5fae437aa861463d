/* bias calibration and ZUPT (features.bias._bias_kernel), one NN-rate sample at a time. The batch
 * code takes the mean, in the bias frame, over the samples [skip, k0 - HYB_LAG) of the initial still
 * run [0, k0), skip = min(HYB_SETTLE, k0 / 4), and subtracts it from sample k0 on. Streaming: once
 * sample k is still, sample k - HYB_LAG is known to lie in that window and joins a compensated
 * running sum, which freezes when the run ends; samples a short run could still include below the
 * settle window wait in `early` until k0 is known. ZUPT (HYB_ZUPT) updates the bias with the sample
 * HYB_LAG ago once a later still run is HYB_NEED + HYB_LAG samples long. */
static void hyb_bias_reset(margnet_hybrid_bias *b)
{
    b->phase = 0;
    b->have = 0;
    b->run = 0;
    b->rp = 0;
    for (int i = 0; i < MARGNET_HYBRID_RING; ++i) {
        for (int j = 0; j < 3; ++j) {
            b->ring[i][j] = 0.0f;
        }
    }
    for (int i = 0; i < MARGNET_HYBRID_EARLY; ++i) {
        for (int j = 0; j < 3; ++j) {
            b->early[i][j] = 0.0f;
        }
    }
    for (int j = 0; j < 3; ++j) {
        b->sum[j] = 0.0f;
        b->comp[j] = 0.0f;
        b->b[j] = 0.0f;
    }
}

/* Kahan summation: the initial still run may last minutes before take-off */
static void hyb_sum_add(margnet_hybrid_bias *b, const float v[3])
{
    for (int j = 0; j < 3; ++j) {
        float y = v[j] - b->comp[j];
        float t = b->sum[j] + y;
        b->comp[j] = (t - b->sum[j]) - y;
        b->sum[j] = t;
    }
}

/* exponential average of the ZUPT updates (tau_bias_s) */
static void hyb_zupt_avg(float b[3], const float v[3])
{
    for (int j = 0; j < 3; ++j) {
        b[j] += hyb_zupt_a * (v[j] - b[j]);
    }
}

static void hyb_bias_track(margnet_hybrid_bias *b, int32_t still, int32_t k, const float v[3])
{
    const float *old;
    for (int j = 0; j < 3; ++j) {
        b->ring[b->rp][j] = v[j];
    }
    b->rp = (b->rp + 1) % MARGNET_HYBRID_RING;
    old = b->ring[b->rp]; /* sample k - HYB_LAG (the oldest in the ring) */
    if (b->phase == 0 && still) {
        int32_t i = k - HYB_LAG;
        if (i >= HYB_SETTLE) {
            hyb_sum_add(b, old);
        } else if (HYB_EARLY_USED && i >= HYB_SKIP_MIN) {
            for (int j = 0; j < 3; ++j) {
                b->early[i - HYB_SKIP_MIN][j] = old[j];
            }
        }
        return;
    }
    if (b->phase == 0) { /* the initial still run ended: k0 = k */
        int32_t skip = k / 4 < HYB_SETTLE ? k / 4 : HYB_SETTLE;
        int32_t end = k - HYB_LAG;
        b->phase = 1;
        if (k >= HYB_NEED && end > skip) {
            float t[3] = {0.0f, 0.0f, 0.0f};
            int32_t stop = end < HYB_SETTLE ? end : HYB_SETTLE;
            for (int32_t i = skip; i < stop; ++i) {
                for (int j = 0; j < 3; ++j) {
                    t[j] += b->early[i - HYB_SKIP_MIN][j];
                }
            }
            for (int j = 0; j < 3; ++j) {
                b->b[j] = (t[j] + b->sum[j]) / (float)(end - skip);
            }
            b->have = 1;
        }
    }
    if (HYB_ZUPT) {
        b->run = still ? b->run + 1 : 0;
        if (b->run >= HYB_NEED + HYB_LAG) {
            if (b->have) {
                hyb_zupt_avg(b->b, old);
            } else {
                for (int j = 0; j < 3; ++j) {
                    b->b[j] = old[j];
                }
            }
            b->have = 1;
        }
    }
}

