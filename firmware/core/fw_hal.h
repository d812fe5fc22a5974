/*
 * fw_hal.h - the few calls the portable firmware core needs from a board.
 *
 * Each port (ports/host, ports/m4) implements these three functions; the fuzzers and the unit
 * tests' shims link the fake (ports/fake/fake_hal.c). Frames travel on a bus index: bus i of a
 * link with an actuator protocol is its system's Link.buses[i]; a policy-action link (the
 * cartpole) has one bus, 0. Everything else in the core is plain C99 without dynamic
 * allocation.
 */
#ifndef FW_HAL_H
#define FW_HAL_H

#ifdef __cplusplus
extern "C" {
#endif

#include <stdint.h>

#define FW_FRAME_MAX_LEN 8u

/* fw_frame_t.flags */
#define FW_FRAME_EXTENDED 0x01u /* 29-bit identifier */
#define FW_FRAME_REMOTE 0x02u   /* remote transmission request */

/* One classic CAN frame. */
typedef struct {
    uint32_t id;                     /* 11-bit (or 29-bit with FW_FRAME_EXTENDED) identifier */
    uint8_t len;                     /* data length, 0..8 */
    uint8_t flags;                   /* FW_FRAME_* */
    uint8_t data[FW_FRAME_MAX_LEN];  /* payload, data[len..7] unspecified */
} fw_frame_t;

/* Queue a frame for transmission on `bus`. Returns 0, or a negative value if it could not be
 * queued (a full queue, or a bus the port does not have). Must not block. */
int fw_hal_send(uint8_t bus, const fw_frame_t *frame);

/* Take one received frame if there is one, with the bus it came on. Returns 1 (frame and *bus
 * filled in), 0 (none waiting) or a negative value on a receive error. Must not block. */
int fw_hal_recv(uint8_t *bus, fw_frame_t *frame);

/* Monotonic time in microseconds; it wraps at 2^32 and the core handles the wrap. */
uint32_t fw_hal_time_us(void);

#ifdef __cplusplus
}
#endif

#endif /* FW_HAL_H */
