/* stillness detector (features.bias.still_mask): first-order low-passes of the gyro, of the specific
 * force and of its squared deviation from that low-pass, each started at the first sample */
static void hyb_detect_start(margnet_hybrid_state *s, const float acc[3], const float gyr[3])
{
    for (int k = 0; k < 3; ++k) {
        s->det_g[k] = gyr[k];
        s->det_a[k] = acc[k];
        s->det_v[k] = 0.0f;
    }
}

static void hyb_detect(margnet_hybrid_state *s, const float acc[3], const float gyr[3])
{
    float d[3];
    for (int k = 0; k < 3; ++k) {
        s->det_g[k] += hyb_det_a * (gyr[k] - s->det_g[k]);
        s->det_a[k] += hyb_det_a * (acc[k] - s->det_a[k]);
    }
    for (int k = 0; k < 3; ++k) {
        d[k] = acc[k] - s->det_a[k];
        s->det_v[k] += hyb_det_a * (d[k] * d[k] - s->det_v[k]);
    }
    {
        float g = sqrtf(s->det_g[0] * s->det_g[0] + s->det_g[1] * s->det_g[1] + s->det_g[2] * s->det_g[2]);
        float an = sqrtf(s->det_a[0] * s->det_a[0] + s->det_a[1] * s->det_a[1] + s->det_a[2] * s->det_a[2]);
        float dev = fabsf(an - hyb_gravity);
        float sd = sqrtf(s->det_v[0] + s->det_v[1] + s->det_v[2]);
        s->still = (g < hyb_gyr_thr) && (dev < hyb_acc_thr) && (sd < hyb_std_thr);
    }
}

static void hyb_detect_stage(margnet_hybrid_state *s, const float acc[3], const float gyr[3])
{
    if (s->k == 0) {
        hyb_detect_start(s, acc, gyr);
    }
    hyb_detect(s, acc, gyr);
}

