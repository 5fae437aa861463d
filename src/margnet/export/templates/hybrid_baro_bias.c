/* output "bias" (features.bias.baro_fuse_z): a_z less the estimated bias b_z */
static void hyb_baro_unbias(const margnet_hybrid_state *s, float az, float out[3])
{
    out[2] = az - s->kx[2];
}

static void hyb_baro_stage(margnet_hybrid_state *s, float az, float z, float out[3])
{
    if (s->k == 0) {
        hyb_baro_start(s, z);
    } else {
        hyb_baro_predict(s);
    }
    hyb_baro_update(s, z);
    hyb_baro_unbias(s, az, out);
    s->kv_prev = s->kx[1];
    s->ku_prev = az;
}

