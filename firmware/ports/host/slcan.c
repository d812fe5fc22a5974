/* slcan.c - parse and format slcan lines (see slcan.h). */
#include "slcan.h"

#include <string.h>

static int hex_value(char c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    if (c >= 'a' && c <= 'f') {
        return c - 'a' + 10;
    }
    return -1;
}

/* Parse n hex digits; returns 0 and *out, or -1. */
static int parse_hex(const char *s, size_t n, uint32_t *out)
{
    uint32_t v = 0u;
    size_t i;

    for (i = 0u; i < n; i++) {
        int d = hex_value(s[i]);
        if (d < 0) {
            return -1;
        }
        v = (v << 4) | (uint32_t)d;
    }
    *out = v;
    return 0;
}

static slcan_result_t parse_frame(const char *line, size_t len, fw_frame_t *frame)
{
    size_t id_digits = (line[0] == 'T' || line[0] == 'R') ? 8u : 3u;
    int remote = (line[0] == 'r' || line[0] == 'R');
    uint32_t id;
    uint32_t dlc;
    uint32_t byte;
    size_t i;

    memset(frame, 0, sizeof(*frame));
    if (len < 2u + id_digits || parse_hex(line + 1, id_digits, &id) != 0 ||
        parse_hex(line + 1 + id_digits, 1u, &dlc) != 0 || dlc > FW_FRAME_MAX_LEN) {
        return SLCAN_ERROR;
    }
    if (id_digits == 3u ? id > 0x7FFu : id > 0x1FFFFFFFu) {
        return SLCAN_ERROR;
    }
    if (len != 2u + id_digits + (remote ? 0u : 2u * dlc)) {
        return SLCAN_ERROR;
    }
    frame->id = id;
    frame->len = (uint8_t)dlc;
    frame->flags = (uint8_t)((id_digits == 8u ? FW_FRAME_EXTENDED : 0u) |
                             (remote ? FW_FRAME_REMOTE : 0u));
    for (i = 0u; !remote && i < dlc; i++) {
        if (parse_hex(line + 2u + id_digits + 2u * i, 2u, &byte) != 0) {
            return SLCAN_ERROR;
        }
        frame->data[i] = (uint8_t)byte;
    }
    return SLCAN_FRAME;
}

slcan_result_t slcan_parse(const char *line, size_t len, fw_frame_t *frame, char reply[8])
{
    reply[0] = '\r';
    reply[1] = '\0';
    if (len == 0u) {
        return SLCAN_COMMAND;  /* empty line: python-can sends none, adapters accept it */
    }
    switch (line[0]) {
    case 't': case 'T': case 'r': case 'R':
        return parse_frame(line, len, frame);
    case 'O': case 'C': case 'L': case 'S': case 's': case 'Z': case 'X': case 'W': case 'M':
    case 'm':
        return SLCAN_COMMAND;
    case 'V':
        memcpy(reply, "V1013\r", 7u);
        return SLCAN_COMMAND;
    case 'N':
        memcpy(reply, "NTPFW\r", 7u);
        return SLCAN_COMMAND;
    case 'F':
        memcpy(reply, "F00\r", 5u);
        return SLCAN_COMMAND;
    default:
        return SLCAN_ERROR;
    }
}

size_t slcan_format(const fw_frame_t *frame, char out[SLCAN_MAX_LINE])
{
    static const char digits[] = "0123456789ABCDEF";
    int extended = (frame->flags & FW_FRAME_EXTENDED) != 0u;
    int remote = (frame->flags & FW_FRAME_REMOTE) != 0u;
    size_t id_digits = extended ? 8u : 3u;
    uint8_t len = (frame->len > FW_FRAME_MAX_LEN) ? (uint8_t)FW_FRAME_MAX_LEN : frame->len;
    size_t n = 0u;
    size_t i;

    out[n++] = remote ? (extended ? 'R' : 'r') : (extended ? 'T' : 't');
    for (i = 0u; i < id_digits; i++) {
        out[n++] = digits[(frame->id >> (4u * (id_digits - 1u - i))) & 0xFu];
    }
    out[n++] = digits[len];
    for (i = 0u; !remote && i < len; i++) {
        out[n++] = digits[frame->data[i] >> 4];
        out[n++] = digits[frame->data[i] & 0xFu];
    }
    out[n++] = '\r';
    return n;
}

int slcan_reader_push(slcan_reader_t *r, char c)
{
    if (c == '\r' || c == '\n') {
        if (c == '\n' && r->len == 0u && r->overflow == 0) {
            return 0;  /* tolerate "\r\n" line ends */
        }
        return r->overflow ? -1 : 1;
    }
    if (r->len >= SLCAN_MAX_LINE) {
        r->overflow = 1;
        return 0;
    }
    r->buf[r->len++] = c;
    return 0;
}

void slcan_reader_reset(slcan_reader_t *r)
{
    r->len = 0u;
    r->overflow = 0;
}
