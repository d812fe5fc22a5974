/*
 * host_args.h - the host firmware's command line, one parser for every link (the flags of
 * contract C2): --listen HOST:PORT, --socketcan IFACE, --timeout-ms N, --once, --lockstep,
 * --verbose, and --reply-grace-ms N for a port that reads several buses.
 */
#ifndef HOST_ARGS_H
#define HOST_ARGS_H

#include <stdint.h>

typedef struct {
    const char *listen;       /* HOST:PORT, or NULL */
    const char *socketcan;    /* IFACE, or NULL */
    uint32_t timeout_us;      /* the watchdog: the link's default unless --timeout-ms */
    uint32_t reply_grace_us;  /* --reply-grace-ms, else its preset default */
    int once;
    int lockstep;
    int verbose;
} host_args_t;

#define HOST_ARGS_SOCKETCAN 0x1u    /* the port offers --socketcan */
#define HOST_ARGS_REPLY_GRACE 0x2u  /* the port offers --reply-grace-ms */

/* Parse argv into *args, whose fields hold the defaults. Returns 0, or 2 after one line on
 * stderr: a bad value, or `usage` for an unknown flag. */
int host_args_parse(int argc, char **argv, unsigned options, const char *usage,
                    host_args_t *args);

#endif /* HOST_ARGS_H */
