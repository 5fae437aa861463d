/* IMUf (Table 5; features.ImufStream): |a|, |w|, mean of |ax|+|ay|+|az| and of
 * (|dax|+|day|+|daz|)/Ts over the last MARGNET_IMUF_WINDOW samples, the past repeating sample 0 */
#define MARGNET_IMUF_WINDOW ${window}
static void imuf_update(margnet_state *s, const float a[3], const float w[3], float f[4])
{
    float sa = fabsf(a[0]) + fabsf(a[1]) + fabsf(a[2]);
    float d = 0.0f, ms = 0.0f, md = 0.0f;
    if (!s->imuf_started) {
        for (int k = 0; k < MARGNET_IMUF_WINDOW; ++k) {
            s->imuf_s[k] = sa;
            s->imuf_d[k] = 0.0f;
        }
        s->imuf_started = 1;
    } else {
        d = (fabsf(a[0] - s->imuf_prev[0]) + fabsf(a[1] - s->imuf_prev[1])
             + fabsf(a[2] - s->imuf_prev[2])) * MARGNET_NN_RATE_HZ;
    }
    for (int k = 0; k < 3; ++k) {
        s->imuf_prev[k] = a[k];
    }
    s->imuf_s[s->imuf_k] = sa;
    s->imuf_d[s->imuf_k] = d;
    s->imuf_k = (s->imuf_k + 1) % MARGNET_IMUF_WINDOW;
    /* sums recomputed every sample: a running sum would drift in float32 */
    for (int k = 0; k < MARGNET_IMUF_WINDOW; ++k) {
        ms += s->imuf_s[k];
        md += s->imuf_d[k];
    }
    f[0] = sqrtf(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
    f[1] = sqrtf(w[0] * w[0] + w[1] * w[1] + w[2] * w[2]);
    f[2] = ms / (float)MARGNET_IMUF_WINDOW;
    f[3] = md / (float)MARGNET_IMUF_WINDOW;
}
