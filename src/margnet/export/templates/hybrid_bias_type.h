/* one bias handler (features.bias.bias_correct): the initial still run's samples in the bias frame
 * (ring of the last MARGNET_HYBRID_RING, the settle window's candidates), their compensated sum, the bias */
typedef struct {
    int32_t phase;  /* 0 while every sample so far was still (the initial still run), then 1 */
    int32_t have;   /* the bias is known */
    int32_t run;    /* ZUPT: length of the current still run */
    int32_t rp;     /* ring position of the next sample */
    float ring[MARGNET_HYBRID_RING][3];
    float early[MARGNET_HYBRID_EARLY][3];
    float sum[3];
    float comp[3];  /* Kahan compensation of sum */
    float b[3];     /* the bias, body or world frame */
} margnet_hybrid_bias;

