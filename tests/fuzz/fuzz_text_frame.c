/* fuzz_text_frame.c - libFuzzer harness: the text frame format "ID#HEX" that mehas-canpipe
 * reads from its arguments and stdin (tools/canframe/mehas_canpipe.c, parse_frame).
 *
 * mehas_canpipe.c is compiled into this harness with its main renamed, so the static parser is
 * tested as shipped, with no change to the tool. The input is split into lines as the tool's
 * stdin loop does. Checks: a parsed frame has an id <= 0x7FF and dlc <= 8, and printing it in the
 * tool's own output form (print_frame's "%03X#" and "%02X" per byte) and parsing that gives the
 * same frame (round trip).
 */
#define main mehas_canpipe_main
#include "../../tools/canframe/mehas_canpipe.c"
#undef main

#include "fuzz_util.h"

static void check_line(const char *s)
{
    mehas_frame_t f, g;
    char line[32];
    int n;
    uint8_t i;
    if (parse_frame(s, &f) != 0) return;
    FZ_ASSERT(f.id <= 0x7FFu && f.dlc <= 8u);
    n = snprintf(line, sizeof line, "%03X#", (unsigned)f.id);
    for (i = 0; i < f.dlc; i++) n += snprintf(line + n, sizeof line - (size_t)n, "%02X", f.data[i]);
    FZ_ASSERT(n > 0 && (size_t)n < sizeof line);
    FZ_ASSERT(parse_frame(line, &g) == 0);
    FZ_ASSERT(g.id == f.id && g.dlc == f.dlc && memcmp(g.data, f.data, sizeof g.data) == 0);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char line[128];
    size_t i = 0;
    while (i < size) {
        size_t j = 0;
        /* one line as fgets(line, 128) gives it: at most 127 bytes, through the newline */
        while (i < size && j < sizeof line - 1u) {
            char c = (char)data[i++];
            line[j++] = c;
            if (c == '\n') break;
        }
        line[j] = '\0';
        {
            char *p = line;
            while (*p == ' ' || *p == '\t') p++;
            if (*p == '\0' || *p == '\n' || *p == '#') continue;
            line[strcspn(line, "\r\n")] = '\0';
            check_line(p);
        }
    }
    return 0;
}
