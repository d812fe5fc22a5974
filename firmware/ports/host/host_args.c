/* host_args.c - see host_args.h. */
#include "host_args.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* A millisecond count in lo..hi from text, or -1. */
static long parse_ms(const char *text, long lo, long hi)
{
    char *end = NULL;
    long ms = strtol(text, &end, 10);

    return (end == text || *end != '\0' || ms < lo || ms > hi) ? -1 : ms;
}

int host_args_parse(int argc, char **argv, unsigned options, const char *usage,
                    host_args_t *args)
{
    int i;

    for (i = 1; i < argc; i++) {
        int has_value = i + 1 < argc;
        if (strcmp(argv[i], "--listen") == 0 && has_value) {
            args->listen = argv[++i];
        } else if ((options & HOST_ARGS_SOCKETCAN) != 0u && strcmp(argv[i], "--socketcan") == 0 &&
                   has_value) {
            args->socketcan = argv[++i];
        } else if (strcmp(argv[i], "--timeout-ms") == 0 && has_value) {
            long ms = strtol(argv[++i], NULL, 10);
            if (ms <= 0 || ms > 60000) {
                fprintf(stderr, "firmware: --timeout-ms must be 1..60000\n");
                return 2;
            }
            args->timeout_us = (uint32_t)ms * 1000u;
        } else if ((options & HOST_ARGS_REPLY_GRACE) != 0u &&
                   strcmp(argv[i], "--reply-grace-ms") == 0 && has_value) {
            long ms = parse_ms(argv[++i], 0, 60000);
            if (ms < 0) {
                fprintf(stderr, "firmware: --reply-grace-ms must be 0..60000\n");
                return 2;
            }
            args->reply_grace_us = (uint32_t)ms * 1000u;
        } else if (strcmp(argv[i], "--once") == 0) {
            args->once = 1;
        } else if (strcmp(argv[i], "--lockstep") == 0) {
            args->lockstep = 1;
        } else if (strcmp(argv[i], "--verbose") == 0) {
            args->verbose = 1;
        } else {
            fprintf(stderr, "%s", usage);
            return 2;
        }
    }
    return 0;
}
