/*
 * main.c - the host port of the policy firmware.
 *
 *   firmware --listen 127.0.0.1:PORT [--timeout-ms N] [--once] [--lockstep] [--verbose]
 *       accept one TCP client at a time and speak slcan with it, as a USB-CAN adapter with the
 *       board behind it would (python-can: interface="slcan", channel="socket://HOST:PORT");
 *       PORT 0 picks a free port. The first line on stdout names the port. Another client
 *       while one is served is closed at once (it reads EOF; one_client.h says why).
 *   firmware --socketcan IFACE [--timeout-ms N] [--lockstep] [--verbose]
 *       a node on a Linux SocketCAN interface (can0, vcan0).
 *   --lockstep  the simulator owns time: the watchdog counts SIM_STEP's SIM_TIME (fw_core.h), so
 *               a stalled simulator or a stalled firmware process changes nothing. Without it the
 *               watchdog counts CLOCK_MONOTONIC, as on a board.
 *   --verbose   on stderr: each watchdog expiry, and per client the frame counters, dropped
 *               transmit frames included.
 *
 * Transmission never blocks: the socket is non-blocking and the answers wait in a bounded
 * queue; when the peer stops reading and the queue is full, whole frames are dropped and
 * counted (tx_dropped here, tx_error in the core), and the control loop and the watchdog keep
 * their timing.
 *
 * This file and the three fw_hal_* functions are all that differ from the Cortex-M4F port.
 */
#define _POSIX_C_SOURCE 200809L

#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <arpa/inet.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#ifdef __linux__
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#endif

#include "fw_core.h"
#include "host_args.h"
#include "one_client.h"
#include "slcan.h"

#define RX_QUEUE 256u
#define TX_BUFFER 4096u
#define KERNEL_TX_BUFFER 16384u  /* SO_SNDBUF of a TCP client (Linux doubles it) */
#define IDLE_WAKE_US 100000u

typedef enum { LINK_SLCAN_TCP, LINK_SOCKETCAN } link_kind_t;

static struct {
    link_kind_t kind;
    int fd;                        /* connected client or CAN socket */
    int listen_fd;                 /* the TCP server while a client is served; -1: none */
    uint32_t refused;              /* connections closed because a client was being served */
    fw_frame_t rx[RX_QUEUE];       /* frames parsed, not yet given to the core */
    uint32_t rx_head, rx_count;
    uint32_t rx_overflow;
    char tx[TX_BUFFER];            /* bytes waiting for the socket, oldest first */
    size_t tx_len;
    uint32_t tx_dropped;           /* frames and replies dropped because tx[] was full */
    slcan_reader_t reader;
    int verbose;
} g_link;

static fw_t g_fw;

static const char *clock_name(void)
{
    return g_fw.run.config.lockstep ? "lockstep (simulated time)" : "real time";
}

/* ---------------------------------------------------------------------------------------- */
/* HAL                                                                                       */

uint32_t fw_hal_time_us(void)
{
    struct timespec ts;

    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (uint32_t)((uint64_t)ts.tv_sec * 1000000u + (uint64_t)ts.tv_nsec / 1000u);
}

int fw_hal_recv(uint8_t *bus, fw_frame_t *frame)
{
    if (g_link.rx_count == 0u) {
        return 0;
    }
    *bus = 0u;  /* one bus */
    *frame = g_link.rx[g_link.rx_head];
    g_link.rx_head = (g_link.rx_head + 1u) % RX_QUEUE;
    g_link.rx_count--;
    return 1;
}

/* Queue whole lines only; when the client stopped reading, drop rather than block. */
static int tx_append(const char *bytes, size_t n)
{
    if (g_link.tx_len + n > TX_BUFFER) {
        g_link.tx_dropped++;
        return -1;
    }
    memcpy(g_link.tx + g_link.tx_len, bytes, n);
    g_link.tx_len += n;
    return 0;
}

int fw_hal_send(uint8_t bus, const fw_frame_t *frame)
{
    if (bus != 0u) {
        return -1;  /* one bus */
    }
#ifdef __linux__
    if (g_link.kind == LINK_SOCKETCAN) {
        struct can_frame cf;
        memset(&cf, 0, sizeof(cf));
        cf.can_id = frame->id | (((frame->flags & FW_FRAME_EXTENDED) != 0u) ? CAN_EFF_FLAG : 0u);
        cf.can_dlc = frame->len;
        memcpy(cf.data, frame->data, frame->len);
        if (write(g_link.fd, &cf, sizeof(cf)) != (ssize_t)sizeof(cf)) {
            g_link.tx_dropped++;  /* non-blocking: a full queue drops the frame */
            return -1;
        }
        return 0;
    }
#endif
    {
        char line[SLCAN_MAX_LINE];
        return tx_append(line, slcan_format(frame, line));
    }
}

/* ---------------------------------------------------------------------------------------- */
/* Transport                                                                                 */

static void rx_push(const fw_frame_t *frame)
{
    if (g_link.rx_count >= RX_QUEUE) {
        g_link.rx_overflow++;
        return;
    }
    g_link.rx[(g_link.rx_head + g_link.rx_count) % RX_QUEUE] = *frame;
    g_link.rx_count++;
}

/* Write what the socket takes now, keep the rest; -1 when the peer is gone. */
static int tx_flush(void)
{
    size_t done = 0u;
    int rc = 0;

    while (done < g_link.tx_len) {
        ssize_t n = write(g_link.fd, g_link.tx + done, g_link.tx_len - done);
        if (n < 0 && errno == EINTR) {
            continue;
        }
        if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK)) {
            break;
        }
        if (n <= 0) {
            rc = -1;
            break;
        }
        done += (size_t)n;
    }
    memmove(g_link.tx, g_link.tx + done, g_link.tx_len - done);
    g_link.tx_len -= done;
    return rc;
}

static int set_nonblocking(int fd)
{
    int flags = fcntl(fd, F_GETFL, 0);
    return (flags < 0 || fcntl(fd, F_SETFL, flags | O_NONBLOCK) != 0) ? -1 : 0;
}

/* Read what is waiting; returns 0, or -1 when the peer closed the link. */
static int link_read(void)
{
#ifdef __linux__
    if (g_link.kind == LINK_SOCKETCAN) {
        struct can_frame cf;
        fw_frame_t frame;
        ssize_t n = read(g_link.fd, &cf, sizeof(cf));
        if (n != (ssize_t)sizeof(cf)) {
            return (n < 0 && (errno == EAGAIN || errno == EINTR)) ? 0 : -1;
        }
        memset(&frame, 0, sizeof(frame));
        frame.id = cf.can_id & (((cf.can_id & CAN_EFF_FLAG) != 0u) ? CAN_EFF_MASK : CAN_SFF_MASK);
        frame.flags = (uint8_t)((((cf.can_id & CAN_EFF_FLAG) != 0u) ? FW_FRAME_EXTENDED : 0u) |
                                (((cf.can_id & CAN_RTR_FLAG) != 0u) ? FW_FRAME_REMOTE : 0u));
        frame.len = (cf.can_dlc > FW_FRAME_MAX_LEN) ? (uint8_t)FW_FRAME_MAX_LEN : cf.can_dlc;
        memcpy(frame.data, cf.data, frame.len);
        rx_push(&frame);
        return 0;
    }
#endif
    {
        char buf[2048];
        ssize_t n = read(g_link.fd, buf, sizeof(buf));
        ssize_t i;
        if (n < 0 && (errno == EAGAIN || errno == EINTR)) {
            return 0;
        }
        if (n <= 0) {
            return -1;
        }
        for (i = 0; i < n; i++) {
            int line = slcan_reader_push(&g_link.reader, buf[i]);
            if (line != 0) {
                fw_frame_t frame;
                char reply[8];
                slcan_result_t r = (line < 0) ? SLCAN_ERROR
                    : slcan_parse(g_link.reader.buf, g_link.reader.len, &frame, reply);
                if (r == SLCAN_FRAME) {
                    rx_push(&frame);
                } else if (r == SLCAN_COMMAND) {
                    (void)tx_append(reply, strlen(reply));
                } else {
                    (void)tx_append("\a", 1u);
                }
                slcan_reader_reset(&g_link.reader);
            }
        }
        return 0;
    }
}

static int listen_tcp(const char *spec)
{
    char host[64];
    const char *colon = strrchr(spec, ':');
    struct sockaddr_in addr;
    socklen_t alen = sizeof(addr);
    int fd;

    if (colon == NULL || (size_t)(colon - spec) >= sizeof(host)) {
        fprintf(stderr, "firmware: --listen wants HOST:PORT, got '%s'\n", spec);
        return -1;
    }
    memcpy(host, spec, (size_t)(colon - spec));
    host[colon - spec] = '\0';
    fd = one_client_listen(host, strtol(colon + 1, NULL, 10));
    if (fd < 0 || getsockname(fd, (struct sockaddr *)&addr, &alen) != 0) {
        fprintf(stderr, "firmware: cannot listen on %s: %s\n", spec, strerror(errno));
        return -1;
    }
    printf("firmware: listening on %s:%u (slcan over TCP), %s, self-test error %g\n", host,
           (unsigned)ntohs(addr.sin_port), clock_name(), (double)g_fw.run.self_test_error);
    fflush(stdout);
    return fd;
}

/* Wait for a client to connect; its descriptor, or -1 when the wake brought none (a
 * connection reset before it was accepted, a signal). */
static int wait_for_client(int server)
{
    struct pollfd pfd;

    pfd.fd = server;
    pfd.events = POLLIN;
    pfd.revents = 0;
    if (poll(&pfd, 1, -1) < 0) {
        return -1;
    }
    return one_client_accept(server);
}

#ifdef __linux__
static int open_socketcan(const char *iface)
{
    struct sockaddr_can addr;
    unsigned index;
    int fd = socket(PF_CAN, SOCK_RAW, CAN_RAW);

    if (fd < 0) {
        fprintf(stderr, "firmware: no SocketCAN here (%s)\n", strerror(errno));
        return -1;
    }
    index = if_nametoindex(iface);
    if (index == 0u) {
        fprintf(stderr, "firmware: no CAN interface '%s': %s\n", iface, strerror(errno));
        return -1;
    }
    memset(&addr, 0, sizeof(addr));
    addr.can_family = AF_CAN;
    addr.can_ifindex = (int)index;
    if (bind(fd, (struct sockaddr *)&addr, sizeof(addr)) != 0) {
        fprintf(stderr, "firmware: cannot bind '%s': %s\n", iface, strerror(errno));
        return -1;
    }
    if (set_nonblocking(fd) != 0) {
        fprintf(stderr, "firmware: cannot make the CAN socket non-blocking: %s\n", strerror(errno));
        return -1;
    }
    printf("firmware: on SocketCAN %s, %s, self-test error %g\n", iface, clock_name(),
           (double)g_fw.run.self_test_error);
    fflush(stdout);
    return fd;
}
#endif

/* --verbose: one line per watchdog expiry, with the core's clock (simulated in lockstep). */
static void report_timeouts(uint32_t *seen)
{
    if (g_fw.run.counters.timeouts != *seen) {
        *seen = g_fw.run.counters.timeouts;
        if (g_link.verbose) {
            uint32_t now = g_fw.run.config.lockstep ? g_fw.run.sim_now_us : fw_hal_time_us();
            fprintf(stderr, "firmware: watchdog expired at %lu us (%s), %lu us after the last "
                    "valid state; %lu frames dropped so far\n", (unsigned long)now, clock_name(),
                    (unsigned long)(uint32_t)(now - g_fw.run.last_valid_us),
                    (unsigned long)g_link.tx_dropped);
        }
    }
}

/* Serve the connected link until it closes; newcomers on the TCP server are refused. */
static void serve(void)
{
    struct pollfd pfd[2];
    nfds_t n_fds = (g_link.listen_fd >= 0) ? 2u : 1u;
    uint32_t timeouts = g_fw.run.counters.timeouts;

    pfd[0].fd = g_link.fd;
    pfd[1].fd = g_link.listen_fd;
    pfd[1].events = POLLIN;
    for (;;) {
        uint32_t wait_us = fw_next_deadline_us(&g_fw, fw_hal_time_us(), IDLE_WAKE_US);
        int ready;
        pfd[0].events = (short)(POLLIN | ((g_link.tx_len > 0u) ? POLLOUT : 0));
        pfd[0].revents = 0;
        pfd[1].revents = 0;
        ready = poll(pfd, n_fds, (int)((wait_us + 999u) / 1000u));
        if (ready < 0 && errno != EINTR) {
            return;
        }
        if (ready > 0 && (pfd[1].revents & POLLIN) != 0) {
            uint32_t refused = one_client_refuse_waiting(g_link.listen_fd);
            g_link.refused += refused;
            if (g_link.verbose && refused > 0u) {
                fprintf(stderr, "firmware: refused %lu more client(s): one is being served\n",
                        (unsigned long)refused);
            }
        }
        if (ready > 0 && (pfd[0].revents & (POLLIN | POLLHUP | POLLERR)) != 0 &&
            link_read() != 0) {
            return;
        }
        while (g_link.rx_count > 0u) {
            (void)fw_poll(&g_fw);
        }
        (void)fw_poll(&g_fw);  /* watchdog */
        report_timeouts(&timeouts);
        if (g_link.kind == LINK_SLCAN_TCP && tx_flush() != 0) {
            return;
        }
    }
}

static const char k_usage[] = "usage: firmware --listen HOST:PORT | --socketcan IFACE "
                              "[--timeout-ms N] [--once] [--lockstep] [--verbose]\n";

int main(int argc, char **argv)
{
    host_args_t args = {NULL, NULL, FW_DEFAULT_TIMEOUT_US, 0u, 0, 0, 0};
    const char *listen_spec;
    const char *iface;
    fw_config_t config;
    int once;

    if (host_args_parse(argc, argv, HOST_ARGS_SOCKETCAN, k_usage, &args) != 0) {
        return 2;
    }
    listen_spec = args.listen;
    iface = args.socketcan;
    once = args.once;
    g_link.verbose = args.verbose;
    config.timeout_us = args.timeout_us;
    config.lockstep = args.lockstep != 0;
    if ((listen_spec == NULL) == (iface == NULL)) {
        fprintf(stderr, "%s", k_usage);
        return 2;
    }
    signal(SIGPIPE, SIG_IGN);
    fw_init(&g_fw, &config, fw_hal_time_us());
    if (g_fw.run.mode == FW_MODE_FAULT) {
        fprintf(stderr, "firmware: policy self-test FAILED (error %g): staying in FAULT\n",
                (double)g_fw.run.self_test_error);
    }
    if (iface != NULL) {
#ifdef __linux__
        g_link.kind = LINK_SOCKETCAN;
        g_link.listen_fd = -1;
        g_link.fd = open_socketcan(iface);
        if (g_link.fd < 0) {
            return 1;
        }
        serve();
        return 0;
#else
        fprintf(stderr, "firmware: SocketCAN needs Linux\n");
        return 1;
#endif
    } else {
        int server = listen_tcp(listen_spec);
        if (server < 0) {
            return 1;
        }
        g_link.kind = LINK_SLCAN_TCP;
        g_link.listen_fd = server;
        for (;;) {
            int sndbuf = (int)KERNEL_TX_BUFFER;
            g_link.fd = wait_for_client(server);
            if (g_link.fd < 0) {
                continue;
            }
            /* A small kernel send buffer keeps the whole transmit path bounded, as a serial
             * adapter's is: answers a peer has not read for long are dropped, not delivered stale. */
            (void)setsockopt(g_link.fd, SOL_SOCKET, SO_SNDBUF, &sndbuf, sizeof(sndbuf));
            slcan_reader_reset(&g_link.reader);
            g_link.rx_count = 0u;
            g_link.tx_len = 0u;
            serve();
            close(g_link.fd);
            if (g_link.verbose) {
                const fw_counters_t *c = &g_fw.run.counters;
                fprintf(stderr, "firmware: client left; steps %lu, timeouts %lu, rx overflow %lu, "
                        "tx dropped %lu, tx errors %lu, refused %lu\n", (unsigned long)c->steps,
                        (unsigned long)c->timeouts, (unsigned long)g_link.rx_overflow,
                        (unsigned long)g_link.tx_dropped, (unsigned long)c->tx_error,
                        (unsigned long)g_link.refused);
            }
            if (once) {
                return 0;
            }
        }
    }
}
