/*
 * policy_step.h - the stand-in policy's step API (contract C1), as an export of a system without
 * a controller of its own has it: the trivial controller over policy.c's own step;
 * policy_step_self_test is policy_self_test, the stand-in's only one.
 */
#ifndef POLICY_STEP_H
#define POLICY_STEP_H

#include "policy.h"

#define POLICY_STEP_STATE_DIM POLICY_STATE_DIM
#define POLICY_STEP_OUT_DIM POLICY_OUT_DIM
typedef policy_ctx_t policy_step_ctx_t;
#include "../stub_step_api.h"

#endif /* POLICY_STEP_H */
