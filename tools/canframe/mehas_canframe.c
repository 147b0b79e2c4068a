/* mehas_canframe.c - encode and decode single mehas CAN frames with the C codec
 * (firmware/proto/mehas_proto.c). A host tool for tests and for poking at a bus by hand.
 *
 *   mehas-canframe encode KIND NODE COUNTER [key=value ...]
 *       prints the frame as ID#HEXDATA (candump/cansend style: 3 hex digits, '#', 16 hex
 *       digits, upper case). Values are the C API's raw integers (the core's Q formats, e.g.
 *       z1_m_q24). Keys left out are 0. See `mehas-canframe help` for the kinds and keys.
 *   mehas-canframe decode ID#HEXDATA
 *       prints key=value lines: id (0xNNN), kind, node, dlc, then (DLC 8 only) counter and
 *       the decoded fields in the same raw integer formats and key names as encode, and last
 *       e2e=ok|crc|bad_counter|bad_dlc|unknown_id (mehas_e2e_check without a track).
 *
 * Exit status: 0 done (whatever e2e says), 2 usage or parse error (message on stderr).
 */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mehas_proto.h"

#define MAX_FIELDS 10

typedef struct {
    const char *name;
    long long min, max; /* accepted input range (the C field's type) */
} field_t;

typedef struct {
    const char *kind;
    uint32_t fn;
    int node_zero_only; /* ESTOP and SUP_HEARTBEAT have node 0 */
    field_t fields[MAX_FIELDS];
    void (*pack)(mehas_frame_t *f, uint8_t node, uint8_t counter, const long long *v);
    void (*unpack)(const mehas_frame_t *f, long long *v);
} kind_t;

#define I32 -2147483647LL - 1LL, 2147483647LL
#define U32 0LL, 4294967295LL
#define U16 0LL, 65535LL
#define U8 0LL, 255LL
#define S8 -128LL, 127LL

/* ---- per-kind glue between the key=value table and the codec structs --------------------- */
static void pk_state(mehas_frame_t *f, uint8_t n, uint8_t c, const long long *v)
{
    mehas_state_wire_t w;
    memset(&w, 0, sizeof w);
    w.z1_m_q24 = (int32_t)v[0];
    w.z2_m_s_q24 = (int32_t)v[1];
    w.z3_m_s2_q16 = (int32_t)v[2];
    mehas_pack_state(f, n, c, &w);
}
static void uk_state(const mehas_frame_t *f, long long *v)
{
    mehas_state_wire_t w;
    memset(&w, 0, sizeof w);
    mehas_unpack_state(f, &w);
    v[0] = w.z1_m_q24;
    v[1] = w.z2_m_s_q24;
    v[2] = w.z3_m_s2_q16;
}
static void pk_state_s(mehas_frame_t *f, uint8_t n, uint8_t c, const long long *v)
{
    mehas_state_wire_t w;
    memset(&w, 0, sizeof w);
    w.s_m_s3_q8 = (int32_t)v[0];
    w.dhat_m_s2_q16 = (int32_t)v[1];
    w.limit_flags = (uint8_t)v[2];
    mehas_pack_state_s(f, n, c, &w);
}
static void uk_state_s(const mehas_frame_t *f, long long *v)
{
    mehas_state_wire_t w;
    memset(&w, 0, sizeof w);
    mehas_unpack_state_s(f, &w);
    v[0] = w.s_m_s3_q8;
    v[1] = w.dhat_m_s2_q16;
    v[2] = w.limit_flags;
}
static void pk_sens_a(mehas_frame_t *f, uint8_t n, uint8_t c, const long long *v)
{
    mehas_sensors_t s;
    memset(&s, 0, sizeof s);
    s.x1_m_q24 = (int32_t)v[0];
    s.x2_m_s_q24 = (int32_t)v[1];
    mehas_pack_sens_a(f, n, c, &s);
}
static void uk_sens_a(const mehas_frame_t *f, long long *v)
{
    mehas_sensors_t s;
    memset(&s, 0, sizeof s);
    mehas_unpack_sens_a(f, &s);
    v[0] = s.x1_m_q24;
    v[1] = s.x2_m_s_q24;
}
static void pk_sens_b(mehas_frame_t *f, uint8_t n, uint8_t c, const long long *v)
{
    mehas_sensors_t s;
    memset(&s, 0, sizeof s);
    s.x3_N_q11 = (int32_t)v[0];
    mehas_pack_sens_b(f, n, c, &s);
}
static void uk_sens_b(const mehas_frame_t *f, long long *v)
{
    mehas_sensors_t s;
    memset(&s, 0, sizeof s);
    mehas_unpack_sens_b(f, &s);
    v[0] = s.x3_N_q11;
}
static void pk_valve(mehas_frame_t *f, uint8_t n, uint8_t c, const long long *v)
{
    mehas_valve_wire_t w;
    w.u_V_q24 = (int32_t)v[0];
    w.dhat_m_s2_q16 = (int32_t)v[1];
    w.limit_flags = (uint8_t)v[2];
    mehas_pack_valve(f, n, c, &w);
}
static void uk_valve(const mehas_frame_t *f, long long *v)
{
    mehas_valve_wire_t w;
    mehas_unpack_valve(f, &w);
    v[0] = w.u_V_q24;
    v[1] = w.dhat_m_s2_q16;
    v[2] = w.limit_flags;
}
static void pk_status(mehas_frame_t *f, uint8_t n, uint8_t c, const long long *v)
{
    mehas_status_wire_t w;
    w.state = (uint8_t)v[0];
    w.fault = (uint8_t)v[1];
    w.numeric_fixed = (uint8_t)v[2];
    w.n_active = (uint8_t)v[3];
    w.n_stale = (uint8_t)v[4];
    w.crc_errors = (uint8_t)v[5];
    w.counter_errors = (uint8_t)v[6];
    w.other_drops = (uint8_t)v[7];
    w.run_id_lsb = (uint8_t)v[8];
    w.nv_fallback = (uint8_t)v[9];
    mehas_pack_status(f, n, c, &w);
}
static void uk_status(const mehas_frame_t *f, long long *v)
{
    mehas_status_wire_t w;
    mehas_unpack_status(f, &w);
    v[0] = w.state;
    v[1] = w.fault;
    v[2] = w.numeric_fixed;
    v[3] = w.n_active;
    v[4] = w.n_stale;
    v[5] = w.crc_errors;
    v[6] = w.counter_errors;
    v[7] = w.other_drops;
    v[8] = w.run_id_lsb;
    v[9] = w.nv_fallback;
}
static void pk_sup_hb(mehas_frame_t *f, uint8_t n, uint8_t c, const long long *v)
{
    mehas_sup_hb_wire_t w;
    (void)n;
    w.run_id = (uint16_t)v[0];
    w.sup_state = (uint8_t)v[1];
    w.session_id = (uint16_t)v[2];
    mehas_pack_sup_heartbeat(f, c, &w);
}
static void uk_sup_hb(const mehas_frame_t *f, long long *v)
{
    mehas_sup_hb_wire_t w;
    mehas_unpack_sup_heartbeat(f, &w);
    v[0] = w.run_id;
    v[1] = w.sup_state;
    v[2] = w.session_id;
}
static void pk_run_cmd(mehas_frame_t *f, uint8_t n, uint8_t c, const long long *v)
{
    mehas_run_cmd_wire_t w;
    w.cmd = (uint8_t)v[0];
    w.run_id = (uint16_t)v[1];
    w.t0_tick = (uint32_t)v[2];
    mehas_pack_run_cmd(f, n, c, &w);
}
static void uk_run_cmd(const mehas_frame_t *f, long long *v)
{
    mehas_run_cmd_wire_t w;
    mehas_unpack_run_cmd(f, &w);
    v[0] = w.cmd;
    v[1] = w.run_id;
    v[2] = w.t0_tick;
}
static void pk_estop(mehas_frame_t *f, uint8_t n, uint8_t c, const long long *v)
{
    (void)n;
    mehas_pack_estop(f, c, (uint8_t)v[0]);
}
static void uk_estop(const mehas_frame_t *f, long long *v)
{
    v[0] = mehas_unpack_estop(f);
}
static void pk_param_req(mehas_frame_t *f, uint8_t n, uint8_t c, const long long *v)
{
    mehas_param_req_wire_t w;
    w.op = (uint8_t)v[0];
    w.param_id = (uint8_t)v[1];
    w.param_index = (uint8_t)v[2];
    w.value_f32 = (uint32_t)v[3];
    mehas_pack_param_req(f, n, c, &w);
}
static void uk_param_req(const mehas_frame_t *f, long long *v)
{
    mehas_param_req_wire_t w;
    mehas_unpack_param_req(f, &w);
    v[0] = w.op;
    v[1] = w.param_id;
    v[2] = w.param_index;
    v[3] = w.value_f32;
}
static void pk_param_rsp(mehas_frame_t *f, uint8_t n, uint8_t c, const long long *v)
{
    mehas_param_rsp_wire_t w;
    w.op = (uint8_t)v[0];
    w.status = (int8_t)v[1];
    w.param_id = (uint8_t)v[2];
    w.value_f32 = (uint32_t)v[3];
    mehas_pack_param_rsp(f, n, c, &w);
}
static void uk_param_rsp(const mehas_frame_t *f, long long *v)
{
    mehas_param_rsp_wire_t w;
    mehas_unpack_param_rsp(f, &w);
    v[0] = w.op;
    v[1] = w.status;
    v[2] = w.param_id;
    v[3] = w.value_f32;
}

static const kind_t KINDS[] = {
    {"state", MEHAS_FN_STATE, 0,
     {{"z1_m_q24", I32}, {"z2_m_s_q24", I32}, {"z3_m_s2_q16", I32}}, pk_state, uk_state},
    {"state_s", MEHAS_FN_STATE_S, 0,
     {{"s_m_s3_q8", I32}, {"dhat_m_s2_q16", I32}, {"limit_flags", U8}}, pk_state_s, uk_state_s},
    {"sens_a", MEHAS_FN_IO_SENS_A, 0, {{"x1_m_q24", I32}, {"x2_m_s_q24", I32}}, pk_sens_a, uk_sens_a},
    {"sens_b", MEHAS_FN_IO_SENS_B, 0, {{"x3_N_q11", I32}}, pk_sens_b, uk_sens_b},
    {"valve", MEHAS_FN_IO_VALVE, 0,
     {{"u_V_q24", I32}, {"dhat_m_s2_q16", I32}, {"limit_flags", U8}}, pk_valve, uk_valve},
    {"status", MEHAS_FN_STATUS, 0,
     {{"state", U8}, {"fault", U8}, {"numeric_fixed", U8}, {"n_active", U8}, {"n_stale", U8},
      {"crc_errors", U8}, {"counter_errors", U8}, {"other_drops", U8}, {"run_id_lsb", U8},
      {"nv_fallback", U8}},
     pk_status, uk_status},
    {"sup_heartbeat", MEHAS_FN_STATUS, 1, {{"run_id", U16}, {"sup_state", U8}, {"session_id", U16}}, pk_sup_hb, uk_sup_hb},
    {"run_cmd", MEHAS_FN_RUN_CMD, 0, {{"cmd", U8}, {"run_id", U16}, {"t0_tick", U32}},
     pk_run_cmd, uk_run_cmd},
    {"estop", MEHAS_FN_ESTOP, 1, {{"reason", U8}}, pk_estop, uk_estop},
    {"param_req", MEHAS_FN_PARAM_REQ, 0,
     {{"op", U8}, {"param_id", U8}, {"param_index", U8}, {"value_f32", U32}},
     pk_param_req, uk_param_req},
    {"param_rsp", MEHAS_FN_PARAM_RSP, 0,
     {{"op", U8}, {"status", S8}, {"param_id", U8}, {"value_f32", U32}},
     pk_param_rsp, uk_param_rsp},
};
#define N_KINDS (sizeof KINDS / sizeof KINDS[0])

static unsigned n_fields(const kind_t *k)
{
    unsigned n = 0u;
    while (n < MAX_FIELDS && k->fields[n].name != NULL) {
        n++;
    }
    return n;
}

static void usage(FILE *out)
{
    size_t i;
    unsigned j;
    fprintf(out,
            "usage: mehas-canframe encode KIND NODE COUNTER [key=value ...]\n"
            "       mehas-canframe decode ID#HEXDATA\n"
            "\n"
            "encode packs one frame with firmware/proto/mehas_proto.c and prints ID#HEXDATA\n"
            "(3 hex digits, '#', 16 hex digits, upper case, like candump/cansend). NODE is the\n"
            "node id 0..127 (run_cmd: the target, 0 = all; estop, sup_heartbeat: 0), COUNTER\n"
            "the alive counter 0..14. Values are integers (decimal or 0x hex) in the C API's raw\n"
            "formats (the core's Q formats); they saturate at the signal's range on the wire.\n"
            "Keys left out are 0.\n"
            "\n"
            "decode prints key=value lines: id=0xNNN, kind, node, dlc, then (DLC 8 only) counter\n"
            "and the fields (same keys and formats as encode), and last\n"
            "e2e=ok|crc|bad_counter|bad_dlc|unknown_id. Exit status 0, or 2 on a usage error.\n"
            "\n"
            "kinds and keys:\n");
    for (i = 0; i < N_KINDS; i++) {
        fprintf(out, "  %-14s", KINDS[i].kind);
        for (j = 0; j < n_fields(&KINDS[i]); j++) {
            fprintf(out, " %s", KINDS[i].fields[j].name);
        }
        fputc('\n', out);
    }
}

/* Integer: optional sign, decimal or 0x hex. */
static int parse_int(const char *s, long long *out)
{
    const char *p = s;
    int neg = 0;
    int base = 10;
    char *end = NULL;
    unsigned long long u;
    if (*p == '-' || *p == '+') {
        neg = (*p == '-');
        p++;
    }
    if (p[0] == '0' && (p[1] == 'x' || p[1] == 'X')) {
        base = 16;
        p += 2;
    }
    if (*p == '\0' || *p == '-' || *p == '+' || *p == ' ') {
        return -1;
    }
    errno = 0;
    u = strtoull(p, &end, base);
    if (errno != 0 || end == p || *end != '\0' || u > 0x7FFFFFFFFFFFFFFFULL) {
        return -1;
    }
    *out = neg ? -(long long)u : (long long)u;
    return 0;
}

static const kind_t *find_kind(const char *name)
{
    size_t i;
    for (i = 0; i < N_KINDS; i++) {
        if (strcmp(KINDS[i].kind, name) == 0) {
            return &KINDS[i];
        }
    }
    return NULL;
}

static void print_frame(const mehas_frame_t *f)
{
    unsigned i;
    printf("%03X#", (unsigned)f->id);
    for (i = 0; i < f->dlc && i < 8u; i++) {
        printf("%02X", (unsigned)f->data[i]);
    }
    putchar('\n');
}

static int cmd_encode(int argc, char **argv)
{
    const kind_t *k;
    long long node, counter, vals[MAX_FIELDS];
    unsigned nf, j;
    int i;
    mehas_frame_t f;
    if (argc < 3) {
        fprintf(stderr, "mehas-canframe: encode needs KIND NODE COUNTER\n");
        return 2;
    }
    k = find_kind(argv[0]);
    if (k == NULL) {
        fprintf(stderr, "mehas-canframe: unknown kind '%s' (see mehas-canframe help)\n", argv[0]);
        return 2;
    }
    if (parse_int(argv[1], &node) != 0 || node < 0 || node > 127 || (k->node_zero_only && node != 0)) {
        fprintf(stderr, "mehas-canframe: bad NODE '%s' (0..127%s)\n", argv[1],
                k->node_zero_only ? "; this kind: 0" : "");
        return 2;
    }
    if (parse_int(argv[2], &counter) != 0 || counter < 0 || counter > 14) {
        fprintf(stderr, "mehas-canframe: bad COUNTER '%s' (0..14)\n", argv[2]);
        return 2;
    }
    nf = n_fields(k);
    for (j = 0; j < MAX_FIELDS; j++) {
        vals[j] = 0;
    }
    for (i = 3; i < argc; i++) {
        const char *eq = strchr(argv[i], '=');
        size_t klen;
        long long v;
        if (eq == NULL) {
            fprintf(stderr, "mehas-canframe: expected key=value, got '%s'\n", argv[i]);
            return 2;
        }
        klen = (size_t)(eq - argv[i]);
        for (j = 0; j < nf; j++) {
            if (strlen(k->fields[j].name) == klen && strncmp(k->fields[j].name, argv[i], klen) == 0) {
                break;
            }
        }
        if (j == nf) {
            fprintf(stderr, "mehas-canframe: kind %s has no key '%.*s'\n", k->kind, (int)klen, argv[i]);
            return 2;
        }
        if (parse_int(eq + 1, &v) != 0 || v < k->fields[j].min || v > k->fields[j].max) {
            fprintf(stderr, "mehas-canframe: bad value for %s: '%s' (integer %lld..%lld)\n",
                    k->fields[j].name, eq + 1, k->fields[j].min, k->fields[j].max);
            return 2;
        }
        vals[j] = v;
    }
    k->pack(&f, (uint8_t)node, (uint8_t)counter, vals);
    print_frame(&f);
    return 0;
}

static int hexval(char c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static int cmd_decode(int argc, char **argv)
{
    const char *s, *hash, *p;
    mehas_frame_t f;
    const kind_t *k = NULL;
    uint32_t fn, node;
    unsigned nd = 0u, idlen, j;
    size_t i;
    int rc;
    long long vals[MAX_FIELDS];
    if (argc != 1) {
        fprintf(stderr, "mehas-canframe: decode needs one ID#HEXDATA\n");
        return 2;
    }
    s = argv[0];
    hash = strchr(s, '#');
    if (hash == NULL || hash == s) {
        fprintf(stderr, "mehas-canframe: expected ID#HEXDATA, got '%s'\n", s);
        return 2;
    }
    idlen = (unsigned)(hash - s);
    if (idlen > 3u) {
        fprintf(stderr, "mehas-canframe: '%.*s' is not an 11-bit ID (1..3 hex digits)\n", (int)idlen, s);
        return 2;
    }
    f.id = 0u;
    for (p = s; p < hash; p++) {
        int h = hexval(*p);
        if (h < 0) {
            fprintf(stderr, "mehas-canframe: bad ID '%.*s'\n", (int)idlen, s);
            return 2;
        }
        f.id = (f.id << 4) | (uint32_t)h;
    }
    if (f.id > 0x7FFu) {
        fprintf(stderr, "mehas-canframe: ID 0x%X exceeds 11 bits\n", (unsigned)f.id);
        return 2;
    }
    p = hash + 1;
    if (strlen(p) % 2u != 0u || strlen(p) > 16u) {
        fprintf(stderr, "mehas-canframe: HEXDATA must be 0..8 bytes as hex digit pairs, got '%s'\n", p);
        return 2;
    }
    memset(f.data, 0, sizeof f.data);
    for (i = 0; p[i] != '\0'; i += 2u) {
        int hi = hexval(p[i]), lo = hexval(p[i + 1u]);
        if (hi < 0 || lo < 0) {
            fprintf(stderr, "mehas-canframe: bad HEXDATA '%s'\n", p);
            return 2;
        }
        f.data[nd++] = (uint8_t)((hi << 4) | lo);
    }
    f.dlc = (uint8_t)nd;

    fn = MEHAS_CAN_FN(f.id);
    node = MEHAS_CAN_NODE(f.id);
    for (i = 0; i < N_KINDS; i++) {
        if (KINDS[i].fn == fn && (KINDS[i].node_zero_only ? node == 0u : 1)) {
            if (fn == MEHAS_FN_STATUS && node == 0u && !KINDS[i].node_zero_only) {
                continue; /* 0x700 is SUP_HEARTBEAT, not STATUS */
            }
            k = &KINDS[i];
            break;
        }
    }
    printf("id=0x%03X\nkind=%s\nnode=%u\ndlc=%u\n", (unsigned)f.id, k ? k->kind : "unknown",
           (unsigned)node, (unsigned)f.dlc);
    if (k == NULL) {
        printf("e2e=unknown_id\n");
        return 0;
    }
    rc = mehas_e2e_check(&f, NULL, NULL);
    if (f.dlc == 8u) {
        printf("counter=%u\n", (unsigned)mehas_frame_counter(&f));
        k->unpack(&f, vals);
        for (j = 0; j < n_fields(k); j++) {
            printf("%s=%lld\n", k->fields[j].name, vals[j]);
        }
    }
    printf("e2e=%s\n", rc == MEHAS_RX_OK ? "ok" : rc == MEHAS_RX_CRC ? "crc"
                       : rc == MEHAS_RX_BAD_COUNTER ? "bad_counter" : "bad_dlc");
    return 0;
}

int main(int argc, char **argv)
{
    if (argc >= 2 && strcmp(argv[1], "encode") == 0) {
        return cmd_encode(argc - 2, argv + 2);
    }
    if (argc >= 2 && strcmp(argv[1], "decode") == 0) {
        return cmd_decode(argc - 2, argv + 2);
    }
    if (argc == 2 && (strcmp(argv[1], "help") == 0 || strcmp(argv[1], "-h") == 0 ||
                      strcmp(argv[1], "--help") == 0)) {
        usage(stdout);
        return 0;
    }
    usage(stderr);
    return 2;
}
