/* fuzz_bus_spec.c - libFuzzer harness: the bus-spec parser (firmware/port/linux/mehas_bus.c,
 * mehas_bus_parse), "socketcan:IFACE" | "udp[:GROUP[:PORT]]", optionally ",io=IOBUS".
 *
 * Checks: a rejected spec gives a one-line message; an accepted one gives two addresses of a
 * known transport with a terminated name (a UDP group in 224.0.0.0/4 and a port >= 1), and
 * formatting an address and parsing it again gives the same address (round trip).
 */
#include <string.h>

#include "fuzz_util.h"
#include "mehas_bus.h"

static void check_addr(const mehas_bus_addr_t *a)
{
    FZ_ASSERT(a->kind == MEHAS_BUS_SOCKETCAN || a->kind == MEHAS_BUS_UDP);
    FZ_ASSERT(memchr(a->name, '\0', sizeof a->name) != NULL && a->name[0] != '\0');
    if (a->kind == MEHAS_BUS_UDP) {
        unsigned b0 = 0;
        FZ_ASSERT(a->port >= 1u);
        FZ_ASSERT(sscanf(a->name, "%u.", &b0) == 1 && b0 >= 224u && b0 <= 239u);
    }
}

static int same(const mehas_bus_addr_t *a, const mehas_bus_addr_t *b)
{
    return a->kind == b->kind && strcmp(a->name, b->name) == 0 && (a->kind != MEHAS_BUS_UDP || a->port == b->port);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char spec[512], err[256], fs[128], is[128], again[300];
    mehas_bus_addr_t field, io, f2, i2;
    if (size > sizeof spec - 1u) return 0;
    memcpy(spec, data, size);
    spec[size] = '\0';
    memset(err, 'x', sizeof err);
    if (mehas_bus_parse(spec, &field, &io, err, sizeof err) != 0) {
        FZ_ASSERT(memchr(err, '\0', sizeof err) != NULL && err[0] != '\0' && strchr(err, '\n') == NULL);
        return 0;
    }
    check_addr(&field);
    check_addr(&io);
    FZ_ASSERT(!same(&field, &io));
    /* round trip: format both and parse "FIELD,io=IO" */
    mehas_bus_format(&field, fs, sizeof fs);
    mehas_bus_format(&io, is, sizeof is);
    FZ_ASSERT(memchr(fs, '\0', sizeof fs) != NULL && memchr(is, '\0', sizeof is) != NULL);
    (void)snprintf(again, sizeof again, "%s,io=%s", fs, is);
    FZ_ASSERT(mehas_bus_parse(again, &f2, &i2, err, sizeof err) == 0);
    FZ_ASSERT(same(&field, &f2) && same(&io, &i2));
    return 0;
}
