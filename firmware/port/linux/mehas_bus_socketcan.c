/* mehas_bus_socketcan.c - the SocketCAN transport of mehas_bus.h: a CAN_RAW socket per bus,
 * receive filters in the kernel (CAN_RAW_FILTER), error frames (bus-off, controller state,
 * restarted) and the kernel's drop count (SO_RXQ_OVFL). Linux only. */
#define _GNU_SOURCE

#include "mehas_bus.h"
#include "mehas_bus_internal.h"

#include <errno.h>
#include <net/if.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/types.h>
#include <sys/uio.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/raw.h>
#include <linux/can/error.h>

static int socketcan_open(mehas_bus_t *bus, const mehas_bus_addr_t *addr, const mehas_bus_filter_t *filters,
                          size_t n_filters, char *err, size_t el)
{
    struct sockaddr_can sa;
    unsigned idx;
    int s, one = 1, e;

    s = socket(PF_CAN, SOCK_RAW | SOCK_CLOEXEC, CAN_RAW);
    if (s < 0) {
        e = errno;
        mehas_bus_seterr(err, el, "%s: socket: %s%s", bus->label, strerror(e),
               e == EAFNOSUPPORT ? " (this kernel has no SocketCAN; use a udp bus)" : "");
        return -1;
    }
    idx = if_nametoindex(addr->name);
    if (idx == 0) {
        e = errno;
        mehas_bus_seterr(err, el, "%s: no such interface (%s)", bus->label, strerror(e));
        (void)close(s);
        return -1;
    }
    if (n_filters > 0) {
        struct can_filter cf[MEHAS_BUS_MAX_FILTERS];
        size_t i;
        for (i = 0; i < n_filters; i++) {
            uint32_t m = filters[i].mask & CAN_SFF_MASK;
            cf[i].can_id = filters[i].id & m;
            cf[i].can_mask = m | CAN_EFF_FLAG | CAN_RTR_FLAG; /* standard data frames only */
        }
        if (setsockopt(s, SOL_CAN_RAW, CAN_RAW_FILTER, cf, (socklen_t)(n_filters * sizeof cf[0])) != 0) {
            e = errno;
            mehas_bus_seterr(err, el, "%s: setsockopt(CAN_RAW_FILTER): %s", bus->label, strerror(e));
            (void)close(s);
            return -1;
        }
    }
#ifdef SO_RXQ_OVFL
    (void)setsockopt(s, SOL_SOCKET, SO_RXQ_OVFL, &one, sizeof one); /* best effort */
#endif
    {
        /* error frames: bus-off, controller (error-passive / back to active), restarted */
        can_err_mask_t em = CAN_ERR_BUSOFF | CAN_ERR_CRTL | CAN_ERR_RESTARTED;
        if (setsockopt(s, SOL_CAN_RAW, CAN_RAW_ERR_FILTER, &em, sizeof em) != 0) {
            e = errno;
            mehas_bus_seterr(err, el, "%s: setsockopt(CAN_RAW_ERR_FILTER): %s", bus->label, strerror(e));
            (void)close(s);
            return -1;
        }
    }
    (void)one;
    memset(&sa, 0, sizeof sa);
    sa.can_family = AF_CAN;
    sa.can_ifindex = (int)idx;
    if (bind(s, (struct sockaddr *)&sa, sizeof sa) != 0) {
        e = errno;
        mehas_bus_seterr(err, el, "%s: bind: %s", bus->label, strerror(e));
        (void)close(s);
        return -1;
    }
    bus->rx_fd = s;
    bus->tx_fd = s;
    return 0;
}

static int socketcan_send(mehas_bus_t *bus, const mehas_frame_t *f)
{
    ssize_t n;
    struct can_frame cf;
    memset(&cf, 0, sizeof cf);
    cf.can_id = f->id;
    cf.len = f->dlc;
    memcpy(cf.data, f->data, f->dlc);
    do n = write(bus->tx_fd, &cf, sizeof cf); while (n < 0 && errno == EINTR);
    if (n < 0) return -errno;
    return (size_t)n == sizeof cf ? 0 : -EIO;
}

/* One non-blocking read (mehas_bus_transport_t.read). */
static int socketcan_read(mehas_bus_t *bus, mehas_frame_t *f)
{
    ssize_t n;
    struct can_frame cf;
    struct iovec iov;
    struct msghdr mh;
    struct cmsghdr *c;
    union {
        char buf[CMSG_SPACE(sizeof(uint32_t))];
        struct cmsghdr align;
    } ctrl;
    iov.iov_base = &cf;
    iov.iov_len = sizeof cf;
    memset(&mh, 0, sizeof mh);
    mh.msg_iov = &iov;
    mh.msg_iovlen = 1;
    mh.msg_control = ctrl.buf;
    mh.msg_controllen = sizeof ctrl.buf;
    n = recvmsg(bus->rx_fd, &mh, MSG_DONTWAIT);
    if (n < 0) return (errno == EAGAIN || errno == EWOULDBLOCK) ? 0 : (errno == EINTR ? 2 : -errno);
    for (c = CMSG_FIRSTHDR(&mh); c != NULL; c = CMSG_NXTHDR(&mh, c)) {
#ifdef SO_RXQ_OVFL
        if (c->cmsg_level == SOL_SOCKET && c->cmsg_type == SO_RXQ_OVFL &&
            c->cmsg_len >= CMSG_LEN(sizeof(uint32_t))) {
            uint32_t drops;
            memcpy(&drops, CMSG_DATA(c), sizeof drops);
            /* the kernel's running count for this socket, as of when this frame was
             * queued: drops show up with the first frame queued after them */
            bus->rx_overruns = drops;
        }
#endif
    }
    if ((size_t)n == sizeof cf && (cf.can_id & CAN_ERR_FLAG) != 0) {
        mehas_bus_note_error_frame(bus, cf.can_id & CAN_ERR_MASK, cf.data, cf.len > 8u ? 8u : cf.len);
        return 2;
    }
    if ((size_t)n != sizeof cf || (cf.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) != 0 ||
        cf.len > 8u) {
        bus->rx_extended++;
        return 2;
    }
    if (!mehas_bus_filter_pass(bus->filters, bus->n_filters, cf.can_id & CAN_SFF_MASK)) return 2;
    memset(f, 0, sizeof *f);
    f->id = cf.can_id & CAN_SFF_MASK;
    f->dlc = cf.len;
    memcpy(f->data, cf.data, cf.len);
    return 1;
}

const mehas_bus_transport_t mehas_bus_transport_socketcan = {socketcan_open, socketcan_send, socketcan_read};
