/* world-fixed bias (frame "world") */
static void hyb_unbias_world(const float b[3], const float a[3], float out[3])
{
    for (int i = 0; i < 3; ++i) {
        out[i] = a[i] - b[i];
    }
}

static void hyb_bias_world(margnet_hybrid_bias *b, int32_t still, int32_t k, const float a[3], float out[3])
{
    if (b->phase == 0 || HYB_ZUPT) {
        hyb_bias_track(b, still, k, a);
    }
    hyb_unbias_world(b->b, a, out);
}

