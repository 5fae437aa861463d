/* logsig(z) = 1 / (1 + exp(-z)) in float32 without libm, so that the loop over a layer's neurons
 * vectorises: exp(x) = 2^n exp(r), n = round(x / ln 2) by the 1.5 * 2^23 rounding constant (its low
 * mantissa bits then hold n), r = x - n ln 2 in two parts (Cody-Waite), exp(r) by the Cephes expf
 * polynomial (|r| <= ln(2) / 2), 2^n written into the exponent bits. |z| is limited to 87 with integer
 * operations on its bits (no float comparison: those would keep the loop from vectorising), so 2^n
 * stays a normal float; NaN passes through. Max relative error 1.5e-7 (1 / (1 + expf(-z)) in float32:
 * the same), measured against a float64 reference over z in [-86, 100]. */
static inline float margnet_logsig(float z)
{
    float x, t, n, r, p, s;
    uint32_t b, a;
    memcpy(&b, &z, sizeof b);
    a = b & 0x7fffffffu;
    a = a > 0x42ae0000u && a <= 0x7f800000u ? 0x42ae0000u : a; /* |z| <= 87, NaN kept */
    b = ((b & 0x80000000u) ^ 0x80000000u) | a;                  /* x = -z */
    memcpy(&x, &b, sizeof x);
    t = x * 1.44269504f + 12582912.0f;
    n = t - 12582912.0f;
    r = x - n * 0.693359375f;
    r = r + n * 2.12194440e-4f;
    p = 1.9875691500e-4f;
    p = p * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    p = p * r * r + r + 1.0f;
    memcpy(&b, &t, sizeof b);
    b = (b + 127u) << 23; /* 2^n: the rounding constant's bits are 0x4b400000 + n */
    memcpy(&s, &b, sizeof s);
    return 1.0f / (1.0f + p * s);
}
