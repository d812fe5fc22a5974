/* The stand-in step: the export's step API (contract C1). */
#ifndef POLICY_STEP_H
#define POLICY_STEP_H
#include "policy.h"
#include "policy_ctl.h"
#define POLICY_STEP_STATE_DIM POLICY_CTL_STATE_DIM
#define POLICY_STEP_OUT_DIM POLICY_CTL_OUT_DIM
typedef policy_ctl_ctx_t policy_step_ctx_t;
#include "../stub_step_api.h"
#endif
