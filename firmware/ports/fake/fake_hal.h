/*
 * fake_hal.h - the HAL of a firmware core on a desk: every frame sent is captured with its bus,
 * nothing is ever received, and the clock is whatever the caller sets. The fuzzers
 * (firmware/fuzz/) and the ctypes shims (firmware/ports/shim/) link it; each chooses how many
 * frames fit before a send fails, as a board's full mailboxes would.
 */
#ifndef FAKE_HAL_H
#define FAKE_HAL_H

#include <stdint.h>

#include "fw_hal.h"

#define FAKE_HAL_MAX_SENT 512u

/* Forget every sent frame; sends beyond `capacity` (at most FAKE_HAL_MAX_SENT) fail. */
void fake_hal_reset(uint32_t capacity, uint32_t now_us);

/* What fw_hal_time_us returns from now on. */
void fake_hal_set_time(uint32_t now_us);

uint32_t fake_hal_sent_count(void);

/* Sent frame i (NULL when i >= fake_hal_sent_count()); its bus into *bus unless bus is NULL. */
const fw_frame_t *fake_hal_sent(uint32_t i, uint8_t *bus);

/* Forget the sent frames, keep the capacity. */
void fake_hal_clear_sent(void);

/* A classic frame from its parts; data beyond 8 bytes is dropped, the rest zeroed. */
void fake_hal_frame(fw_frame_t *frame, uint32_t id, uint8_t flags, uint8_t len,
                    const uint8_t *data);

#endif /* FAKE_HAL_H */
