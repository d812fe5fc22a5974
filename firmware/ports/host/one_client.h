/*
 * one_client.h - one TCP client per listening socket, and a prompt answer to every other one.
 *
 * The board behind a USB-CAN adapter has one host. A second connection while one is served is
 * accepted and closed at once (it reads EOF), instead of waiting in the listen backlog behind a
 * first client that may never leave: an idle connection can then make others fail fast, never
 * hang. The served client is never dropped for being idle: in lockstep the simulator owns time
 * and may stall for as long as it likes (SIGSTOP, a debugger, a starved CPU) without changing
 * the run, so no wall-clock condition may end its link.
 */
#ifndef ONE_CLIENT_H
#define ONE_CLIENT_H

#include <stdint.h>

#define ONE_CLIENT_BACKLOG 8         /* newcomers wait here only until the next refusal pass */
#define ONE_CLIENT_MAX_REFUSALS 16u  /* bound on one refusal pass */

/* A non-blocking TCP socket listening on host:port (port 0: a free one); -1 and errno. */
int one_client_listen(const char *host, long port);

/* Accept the next waiting connection as the client (non-blocking, TCP_NODELAY); -1: none. */
int one_client_accept(int listen_fd);

/* Accept and close every connection waiting on listen_fd; returns how many were refused. */
uint32_t one_client_refuse_waiting(int listen_fd);

#endif /* ONE_CLIENT_H */
