/*
 * fw_shim.c - a fake HAL around the firmware core, built as a shared library that the pytest
 * suite drives through ctypes: frames in with an explicit time, sent frames captured.
 */
#include <stdint.h>
#include <string.h>

#include "fw_core.h"

#define SHIM_MAX_SENT 64u

static fw_t shim_fw_state;
static fw_frame_t shim_out[SHIM_MAX_SENT];
static uint32_t shim_n_out;
static uint32_t shim_now;

int fw_hal_send(const fw_frame_t *frame)
{
    if (shim_n_out >= SHIM_MAX_SENT) {
        return -1;
    }
    shim_out[shim_n_out++] = *frame;
    return 0;
}

int fw_hal_recv(fw_frame_t *frame)
{
    (void)frame;
    return 0;
}

uint32_t fw_hal_time_us(void)
{
    return shim_now;
}

void shim_init(uint32_t timeout_us, uint32_t now_us, int lockstep)
{
    fw_config_t config;

    config.timeout_us = timeout_us;
    config.lockstep = lockstep != 0;
    shim_now = now_us;
    shim_n_out = 0u;
    fw_init(&shim_fw_state, &config, now_us);
}

void shim_frame(uint32_t id, uint8_t flags, uint8_t len, const uint8_t *data, uint32_t now_us)
{
    fw_frame_t frame;

    memset(&frame, 0, sizeof(frame));
    frame.id = id;
    frame.flags = flags;
    frame.len = len;
    memcpy(frame.data, data, (len < FW_FRAME_MAX_LEN) ? len : FW_FRAME_MAX_LEN);
    shim_now = now_us;
    fw_handle_frame(&shim_fw_state, &frame, now_us);
}

void shim_tick(uint32_t now_us)
{
    shim_now = now_us;
    fw_tick(&shim_fw_state, now_us);
}

uint32_t shim_sent_count(void)
{
    return shim_n_out;
}

/* Copies sent frame i; returns its length, or -1. */
int shim_sent(uint32_t i, uint32_t *id, uint8_t *data)
{
    if (i >= shim_n_out) {
        return -1;
    }
    *id = shim_out[i].id;
    memcpy(data, shim_out[i].data, FW_FRAME_MAX_LEN);
    return shim_out[i].len;
}

void shim_clear_sent(void)
{
    shim_n_out = 0u;
}

int shim_mode(void)
{
    return (int)shim_fw_state.mode;
}

void shim_counters(fw_counters_t *out)
{
    *out = shim_fw_state.counters;
}

float shim_prev_action(void)
{
    return shim_fw_state.policy.prev_action[0];
}
