/* policy.c - the stand-in policy of policy.h. */
#include "policy.h"

#include <math.h>

float stub_policy_gain = 1.0f;
int stub_policy_clip = 1;
float stub_policy_self_test_error = 0.0f;

void policy_init(policy_ctx_t *ctx)
{
    ctx->prev_action[0] = 0.0f;
}

int policy_step(policy_ctx_t *ctx, const float state[POLICY_STATE_DIM],
                float command[POLICY_OUT_DIM])
{
    float u;
    unsigned i;

    for (i = 0u; i < POLICY_STATE_DIM; i++) {
        if (!isfinite(state[i])) {
            command[0] = 0.0f;
            ctx->prev_action[0] = 0.0f;
            return POLICY_ERR_INPUT_NONFINITE;
        }
    }
    u = stub_policy_gain * (state[0] + 2.0f * state[1] + 0.1f * state[2] + 0.2f * state[3]) +
        2.0f * ctx->prev_action[0];
    if (stub_policy_clip != 0) {
        u = (u > 4.0f) ? 4.0f : ((u < -4.0f) ? -4.0f : u);
    }
    command[0] = u;
    ctx->prev_action[0] = u / 4.0f;
    return POLICY_OK;
}

float policy_self_test(void)
{
    return stub_policy_self_test_error;
}
