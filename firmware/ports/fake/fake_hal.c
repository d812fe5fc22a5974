/* fake_hal.c - see fake_hal.h. */
#include <string.h>

#include "fake_hal.h"

static fw_frame_t g_sent[FAKE_HAL_MAX_SENT];
static uint8_t g_sent_bus[FAKE_HAL_MAX_SENT];
static uint32_t g_n_sent;
static uint32_t g_capacity = FAKE_HAL_MAX_SENT;
static uint32_t g_now_us;

int fw_hal_send(uint8_t bus, const fw_frame_t *frame)
{
    if (g_n_sent >= g_capacity) {
        return -1;
    }
    g_sent_bus[g_n_sent] = bus;
    g_sent[g_n_sent++] = *frame;
    return 0;
}

int fw_hal_recv(uint8_t *bus, fw_frame_t *frame)
{
    (void)bus;
    (void)frame;
    return 0;
}

uint32_t fw_hal_time_us(void)
{
    return g_now_us;
}

void fake_hal_reset(uint32_t capacity, uint32_t now_us)
{
    g_capacity = (capacity < FAKE_HAL_MAX_SENT) ? capacity : FAKE_HAL_MAX_SENT;
    g_n_sent = 0u;
    g_now_us = now_us;
}

void fake_hal_set_time(uint32_t now_us)
{
    g_now_us = now_us;
}

uint32_t fake_hal_sent_count(void)
{
    return g_n_sent;
}

const fw_frame_t *fake_hal_sent(uint32_t i, uint8_t *bus)
{
    if (i >= g_n_sent) {
        return NULL;
    }
    if (bus != NULL) {
        *bus = g_sent_bus[i];
    }
    return &g_sent[i];
}

void fake_hal_clear_sent(void)
{
    g_n_sent = 0u;
}

void fake_hal_frame(fw_frame_t *frame, uint32_t id, uint8_t flags, uint8_t len,
                    const uint8_t *data)
{
    memset(frame, 0, sizeof(*frame));
    frame->id = id;
    frame->flags = flags;
    frame->len = len;
    memcpy(frame->data, data, (len < FW_FRAME_MAX_LEN) ? len : FW_FRAME_MAX_LEN);
}
