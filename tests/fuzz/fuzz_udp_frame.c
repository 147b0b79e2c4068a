/* fuzz_udp_frame.c - libFuzzer harness: the UDP transport's datagram decoder
 * (firmware/port/linux/mehas_bus_udp.c, mehas_udp_decode: python-can's udp_multicast msgpack map),
 * the receive path of every frame on the udp bus.
 *
 * Checks: the decoder reads only the datagram (ASan), never returns more than 64 data bytes;
 * an accepted classic frame has an 11-bit id and dlc <= 8 and survives encode -> decode
 * unchanged (round trip through mehas_udp_encode, the transmit path).
 */
#include <string.h>

#include "fuzz_util.h"
#include "mehas_bus_internal.h"

static void roundtrip(const mehas_frame_t *f)
{
    uint8_t buf[MEHAS_UDP_ENCODED_MAX];
    mehas_udp_msg_t m;
    mehas_frame_t g;
    size_t n = mehas_udp_encode(f, 1765800000.25, buf, sizeof buf);
    FZ_ASSERT(n > 0u && n <= sizeof buf);
    FZ_ASSERT(mehas_udp_decode(buf, n, &m) == 0);
    FZ_ASSERT(m.timestamp == 1765800000.25);
    FZ_ASSERT(mehas_udp_to_frame(&m, &g) == 1);
    FZ_ASSERT(g.id == f->id && g.dlc == f->dlc && memcmp(g.data, f->data, f->dlc) == 0);
    FZ_ASSERT(mehas_udp_encode(f, 0.0, buf, 16u) == 0u); /* too small a buffer: refused, not overrun */
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    mehas_udp_msg_t m;
    mehas_frame_t f;
    uint8_t *copy;
    int rc;
    if (size > MEHAS_UDP_MAX_DATAGRAM) return 0;
    /* an exact-size heap copy, so a read past the datagram is an ASan report */
    copy = (uint8_t *)malloc(size ? size : 1u);
    FZ_ASSERT(copy != NULL);
    if (size) memcpy(copy, data, size);
    rc = mehas_udp_decode(copy, size, &m);
    FZ_ASSERT(rc == 0 || rc == -1);
    if (rc == 0) {
        FZ_ASSERT(m.data_len <= sizeof m.data);
        FZ_ASSERT(m.is_extended_id ? m.arbitration_id < 0x20000000u : m.arbitration_id < 0x800u);
        if (mehas_udp_to_frame(&m, &f)) {
            FZ_ASSERT(f.dlc <= 8u && f.id <= 0x7FFu && !m.is_remote_frame && !m.is_extended_id);
            roundtrip(&f);
        }
    }
    free(copy);
    /* the input read as a frame to send: encode -> decode gives it back */
    if (size >= 3u) {
        memset(&f, 0, sizeof f);
        f.id = ((uint32_t)data[0] | ((uint32_t)data[1] << 8)) & 0x7FFu;
        f.dlc = (uint8_t)(data[2] % 9u);
        memcpy(f.data, data + 3, size - 3u < f.dlc ? size - 3u : f.dlc);
        roundtrip(&f);
    }
    return 0;
}
