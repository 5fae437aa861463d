/* body-fixed bias (frame "body"): tracked as R^T a, subtracted as R b */
static void hyb_to_body(float R[3][3], const float a[3], float v[3])
{
    for (int j = 0; j < 3; ++j) {
        v[j] = R[0][j] * a[0] + R[1][j] * a[1] + R[2][j] * a[2];
    }
}

static void hyb_unbias_body(float R[3][3], const float b[3], const float a[3], float out[3])
{
    for (int i = 0; i < 3; ++i) {
        out[i] = a[i] - (R[i][0] * b[0] + R[i][1] * b[1] + R[i][2] * b[2]);
    }
}

static void hyb_bias_body(margnet_hybrid_bias *b, int32_t still, int32_t k, float R[3][3], const float a[3],
                          float out[3])
{
    if (b->phase == 0 || HYB_ZUPT) {
        float v[3];
        hyb_to_body(R, a, v);
        hyb_bias_track(b, still, k, v);
    }
    hyb_unbias_body(R, b->b, a, out);
}

