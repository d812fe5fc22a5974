/*
 * slcan.h - the serial-line CAN (Lawicel) text protocol that USB-CAN adapters speak, and
 * python-can's `slcan` interface with them: one command per line, ended by '\r'.
 *   tIIILDD..  11-bit data frame     TIIIIIIIILDD..  29-bit data frame
 *   rIIIL      11-bit remote frame   RIIIIIIIIL      29-bit remote frame
 *   O C L Sn sXXXX V N F Zn          open, close, listen, bitrate, ...: answered, no effect
 * Here the host firmware plays adapter and board at once, so "the bus" is the TCP stream.
 */
#ifndef SLCAN_H
#define SLCAN_H

#include <stddef.h>
#include <stdint.h>

#include "fw_hal.h"

#define SLCAN_MAX_LINE 32u  /* longest valid line (T + 8 + 1 + 16 = 26) with margin */

typedef enum {
    SLCAN_FRAME = 1,    /* *frame filled in */
    SLCAN_COMMAND = 0,  /* a control command: reply with *reply (may be "\r") */
    SLCAN_ERROR = -1    /* malformed: reply "\a" */
} slcan_result_t;

/* Parse one line (without its '\r'). reply receives at most 8 bytes, NUL-terminated. */
slcan_result_t slcan_parse(const char *line, size_t len, fw_frame_t *frame, char reply[8]);

/* Format a frame as an slcan line with its '\r'; returns the length (< SLCAN_MAX_LINE). */
size_t slcan_format(const fw_frame_t *frame, char out[SLCAN_MAX_LINE]);

/* Splits a byte stream into lines; bounded, overlong lines are reported as errors. */
typedef struct {
    char buf[SLCAN_MAX_LINE];
    size_t len;
    int overflow;
} slcan_reader_t;

/* Feed one byte; returns 1 when a complete line is in r->buf[0..r->len), -1 when an overlong
 * line ended, 0 otherwise. */
int slcan_reader_push(slcan_reader_t *r, char c);

/* Call after handling a line (push returned nonzero). */
void slcan_reader_reset(slcan_reader_t *r);

#endif /* SLCAN_H */
