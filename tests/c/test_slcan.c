/* test_slcan.c - the SLCAN line codec (firmware/proto/mehas_slcan.c): every frame shape round
 * trips, malformed lines are rejected with the right error, long lines are skipped whole, and
 * a byte stream split anywhere gives the same frames. */
#include "mehas_slcan.h"
#include "mtest.h"

static int feed_str(mehas_slcan_rx_t *rx, const char *s, mehas_slcan_msg_t *m)
{
    int last = MEHAS_SLCAN_NONE;
    for (; *s; s++) {
        const int k = mehas_slcan_feed(rx, (uint8_t)*s, m);
        if (k != MEHAS_SLCAN_NONE) last = k;
    }
    return last;
}

int main(void)
{
    mehas_slcan_rx_t rx;
    mehas_slcan_msg_t m;
    mehas_frame_t f, g;
    char buf[32];
    uint32_t id, i, dlc, seed = 12345u;
    int n;

    /* round trip over ids, DLCs and data, through the byte-wise parser */
    mehas_slcan_rx_init(&rx);
    for (id = 0; id <= 0x7FFu; id += 0x7Fu) {
        for (dlc = 0; dlc <= 8u; dlc++) {
            f.id = id;
            f.dlc = (uint8_t)dlc;
            for (i = 0; i < 8u; i++) {
                seed = seed * 1103515245u + 12345u;
                f.data[i] = i < dlc ? (uint8_t)(seed >> 16) : 0u;
            }
            n = mehas_slcan_encode(&f, buf, sizeof buf);
            CHECK(n == (int)(6u + 2u * dlc));
            g.id = 0xFFFFu;
            for (i = 0; i < (uint32_t)n; i++) {
                const int k = mehas_slcan_feed(&rx, (uint8_t)buf[i], &m);
                CHECK(k == (i + 1u == (uint32_t)n ? MEHAS_SLCAN_FRAME : MEHAS_SLCAN_NONE));
                if (k == MEHAS_SLCAN_FRAME) g = m.frame;
            }
            CHECK(g.id == f.id && g.dlc == f.dlc && memcmp(g.data, f.data, 8) == 0);
        }
    }
    /* the exact text, lower-case hex accepted */
    f.id = 0x123u; f.dlc = 2u; f.data[0] = 0xABu; f.data[1] = 0x01u;
    n = mehas_slcan_encode(&f, buf, sizeof buf);
    CHECK(n == 10 && memcmp(buf, "t1232AB01\r", 10) == 0);
    CHECK(feed_str(&rx, "t1232ab01\r", &m) == MEHAS_SLCAN_FRAME && m.frame.data[0] == 0xABu);
    CHECK(mehas_slcan_encode(&f, buf, 9u) == MEHAS_SLCAN_ERR_ARG);
    f.id = 0x800u;
    CHECK(mehas_slcan_encode(&f, buf, sizeof buf) == MEHAS_SLCAN_ERR_ARG);

    /* commands and replies */
    CHECK(feed_str(&rx, "O\r", &m) == MEHAS_SLCAN_OPEN);
    CHECK(feed_str(&rx, "C\r", &m) == MEHAS_SLCAN_CLOSE);
    CHECK(feed_str(&rx, "S8\r", &m) == MEHAS_SLCAN_SPEED && m.arg == 8u);
    CHECK(feed_str(&rx, "S9\r", &m) == MEHAS_SLCAN_ERR_SYNTAX);
    CHECK(feed_str(&rx, "V\r", &m) == MEHAS_SLCAN_VERSION && m.arg == 0u);
    CHECK(feed_str(&rx, "V1013\r", &m) == MEHAS_SLCAN_VERSION && m.arg == 0x1013u);
    CHECK(feed_str(&rx, "\r", &m) == MEHAS_SLCAN_ACK);
    CHECK(feed_str(&rx, "\a", &m) == MEHAS_SLCAN_NACK);
    CHECK(feed_str(&rx, "z\r", &m) == MEHAS_SLCAN_TX_ACK);
    CHECK(feed_str(&rx, "F\r", &m) == MEHAS_SLCAN_OTHER && m.cmd == 'F');
    CHECK(feed_str(&rx, "\nO\r\n", &m) == MEHAS_SLCAN_OPEN); /* LF ignored */
    /* 29-bit and remote frames are parsed, and told apart */
    CHECK(feed_str(&rx, "T1FFFFFFF1AA\r", &m) == MEHAS_SLCAN_EXT_FRAME && m.frame.id == 0x1FFFFFFFu);
    CHECK(feed_str(&rx, "T200000001AA\r", &m) == MEHAS_SLCAN_ERR_SYNTAX);
    CHECK(feed_str(&rx, "r1238\r", &m) == MEHAS_SLCAN_REMOTE && m.frame.dlc == 8u);

    /* malformed frames */
    CHECK(feed_str(&rx, "t1239\r", &m) == MEHAS_SLCAN_ERR_SYNTAX);          /* DLC 9 */
    CHECK(feed_str(&rx, "t1232AB\r", &m) == MEHAS_SLCAN_ERR_SYNTAX);        /* short data */
    CHECK(feed_str(&rx, "t1232AB0102\r", &m) == MEHAS_SLCAN_ERR_SYNTAX);    /* long data */
    CHECK(feed_str(&rx, "t1G32AB01\r", &m) == MEHAS_SLCAN_ERR_SYNTAX);      /* bad id digit */
    CHECK(feed_str(&rx, "t8001AA\r", &m) == MEHAS_SLCAN_ERR_SYNTAX);        /* id > 0x7FF */
    CHECK(feed_str(&rx, "t12\r", &m) == MEHAS_SLCAN_ERR_SYNTAX);
    CHECK(feed_str(&rx, "t\r", &m) == MEHAS_SLCAN_ERR_SYNTAX);
    /* a too-long line is one error, and the parser is in step again right after it */
    CHECK(feed_str(&rx, "t123811223344556677889900112233445566\r", &m) == MEHAS_SLCAN_ERR_LONG);
    CHECK(feed_str(&rx, "t1231FF\r", &m) == MEHAS_SLCAN_FRAME && m.frame.data[0] == 0xFFu);
    /* a BEL inside a line ends it */
    CHECK(feed_str(&rx, "t12\a", &m) == MEHAS_SLCAN_ERR_SYNTAX);
    /* NULL arguments */
    CHECK(mehas_slcan_feed(0, 'x', &m) == MEHAS_SLCAN_ERR_ARG);
    CHECK(mehas_slcan_parse_line(0, 3u, '\r', &m) == MEHAS_SLCAN_ERR_ARG);
    CHECK(mehas_slcan_encode(0, buf, sizeof buf) == MEHAS_SLCAN_ERR_ARG);
    return MTEST_SUMMARY("test_slcan");
}
