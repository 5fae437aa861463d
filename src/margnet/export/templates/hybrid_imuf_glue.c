/* IMUf of the paper chain (chain_imuf.c) on this state: its fields have the chain's names */
typedef margnet_hybrid_state margnet_state;
#define MARGNET_NN_RATE_HZ MARGNET_HYBRID_NN_RATE_HZ

