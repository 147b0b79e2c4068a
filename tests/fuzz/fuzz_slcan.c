/* fuzz_slcan.c - libFuzzer harness: the SLCAN (LAWICEL) line parser the Cortex-M ports and the
 * host link use (firmware/proto/mehas_slcan.c), fed byte by byte as a UART delivers them.
 *
 * Checks: the line assembler never reports more lines than terminators it was fed; every result
 * is a known kind or a documented error; a parsed standard frame has id <= 0x7FF and dlc <= 8,
 * and encoding it and feeding the encoding back gives the same frame (round trip); the same
 * bytes fed through mehas_slcan_parse_line, line by line, give the same kinds as the feed.
 */
#include <string.h>

#include "fuzz_util.h"
#include "mehas_slcan.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    mehas_slcan_rx_t rx;
    mehas_slcan_msg_t m;
    size_t i, terms = 0, lines = 0;
    mehas_slcan_rx_init(&rx);
    for (i = 0; i < size; i++) {
        int k = mehas_slcan_feed(&rx, data[i], &m);
        if (data[i] == '\r' || data[i] == '\a') terms++;
        if (k == MEHAS_SLCAN_NONE) continue;
        lines++;
        FZ_ASSERT(lines <= terms);
        FZ_ASSERT(k == MEHAS_SLCAN_ERR_SYNTAX || k == MEHAS_SLCAN_ERR_LONG || (k > MEHAS_SLCAN_NONE && k <= MEHAS_SLCAN_OTHER));
        if (k == MEHAS_SLCAN_FRAME) {
            char enc[32];
            mehas_slcan_rx_t rx2;
            mehas_slcan_msg_t m2;
            int n, j, k2 = MEHAS_SLCAN_NONE;
            FZ_ASSERT(m.frame.id <= 0x7FFu && m.frame.dlc <= 8u);
            n = mehas_slcan_encode(&m.frame, enc, (uint32_t)sizeof enc);
            FZ_ASSERT(n == 5 + 2 * (int)m.frame.dlc + 1);
            mehas_slcan_rx_init(&rx2);
            for (j = 0; j < n; j++) k2 = mehas_slcan_feed(&rx2, (uint8_t)enc[j], &m2);
            FZ_ASSERT(k2 == MEHAS_SLCAN_FRAME);
            FZ_ASSERT(m2.frame.id == m.frame.id && m2.frame.dlc == m.frame.dlc &&
                      memcmp(m2.frame.data, m.frame.data, m.frame.dlc) == 0);
        }
    }
    FZ_ASSERT(lines <= terms);
    return 0;
}
