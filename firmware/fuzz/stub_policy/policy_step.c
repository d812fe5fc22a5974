/* policy_step.c - the stand-in's step API around policy.c, as the export's trivial step is. */
#include "policy_step.h"

void policy_step_reset(policy_step_ctx_t *ctx, const float state[POLICY_STEP_STATE_DIM])
{
    (void)state; /* the previous action starts at 0 whatever the state */
    policy_init(ctx);
}

float policy_step_self_test(void)
{
    return policy_self_test();
}
