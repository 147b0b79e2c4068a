/* fuzz_canframe_cli.c - libFuzzer harness: mehas-canframe's command line
 * (tools/canframe/mehas_canframe.c): `encode KIND NODE COUNTER key=value...` (its integer and
 * key=value parsing) and `decode ID#HEXDATA` (its own reader of the text frame format).
 *
 * The tool is compiled into the harness with its main renamed and its error stream sent to
 * /dev/null (libFuzzer's -close_fd_mask=1 silences its stdout), so it runs as shipped. The input
 * is split at NUL bytes into arguments, after a first byte choosing encode or decode. Checks:
 * the exit status is 0 or 2, nothing reads or writes out of bounds (ASan) or overflows (UBSan).
 */
#include <stdio.h>

static FILE *fz_quiet;
#undef stderr /* glibc: a macro for itself */
#define stderr fz_quiet
#define main mehas_canframe_main
#include "../../tools/canframe/mehas_canframe.c"
#undef main
#undef stderr
#define stderr stderr

#include "fuzz_util.h"

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    fz_quiet = fopen("/dev/null", "w");
    return fz_quiet == NULL;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static char buf[1024];
    char *args[16];
    int argc = 2, rc;
    size_t i, start;
    if (size < 1u || size > sizeof buf - 1u) return 0;
    memcpy(buf, data + 1, size - 1u);
    buf[size - 1u] = '\0';
    args[0] = (char *)"mehas-canframe";
    args[1] = (char *)((data[0] & 1u) ? "decode" : "encode");
    for (i = 0, start = 0; i < size && argc < 15; i++) {
        if (buf[i] == '\0') {
            args[argc++] = buf + start;
            start = i + 1u;
            if (start >= size - 1u) break;
        }
    }
    args[argc] = NULL;
    rc = mehas_canframe_main(argc, args);
    FZ_ASSERT(rc == 0 || rc == 2);
    return 0;
}
