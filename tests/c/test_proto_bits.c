/* test_proto_bits.c - the codec's bit-field helpers (firmware/proto/mehas_proto.c, included
 * here to reach its static functions) against the bit-at-a-time definition: every start and
 * length (start + len <= 64, len 1..32), each with random frame bytes and values, both the bits
 * written and the bits left alone. */
#include "../../firmware/proto/mehas_proto.c"
#include "mtest.h"

static void ref_put(uint8_t d[8], uint32_t start, uint32_t len, uint32_t v)
{
    uint32_t i;
    for (i = 0u; i < len; i++) {
        const uint32_t pos = start + i, b = (v >> i) & 1u;
        d[pos >> 3] = (uint8_t)(((uint32_t)d[pos >> 3] & ~(1u << (pos & 7u))) | (b << (pos & 7u)));
    }
}

static uint32_t ref_get(const uint8_t d[8], uint32_t start, uint32_t len)
{
    uint32_t i, v = 0u;
    for (i = 0u; i < len; i++) {
        const uint32_t pos = start + i;
        v |= (((uint32_t)d[pos >> 3] >> (pos & 7u)) & 1u) << i;
    }
    return v;
}

/* the int64 definition q_to_wire had: floor((v + 2^(k-1)) / 2^k), saturated to len bits */
static int32_t ref_q_to_wire(int32_t v, uint32_t k, uint32_t len)
{
    const int64_t hi = ((int64_t)1 << (len - 1u)) - 1, lo = -hi - 1;
    int64_t x = (int64_t)v + ((k == 0u) ? 0 : ((int64_t)1 << (k - 1u)));
    int64_t w = (x >= 0) ? (x >> k) : ~((~x) >> k);
    return (int32_t)((w > hi) ? hi : ((w < lo) ? lo : w));
}

static uint32_t rng_state = 12345u;
static uint32_t rnd(void)
{
    rng_state = rng_state * 1664525u + 1013904223u;
    return rng_state ^ (rng_state >> 15);
}

int main(void)
{
    uint32_t start, len, rep, bad_put = 0u, bad_get = 0u, bad_signed = 0u, bad_sw = 0u, cases = 0u;
    for (len = 1u; len <= 32u; len++) {
        for (start = 0u; start + len <= 64u; start++) {
            for (rep = 0u; rep < 64u; rep++) {
                uint8_t a[8], b[8];
                uint32_t i, v = rnd();
                int32_t sv;
                for (i = 0u; i < 8u; i++) {
                    a[i] = b[i] = (uint8_t)rnd();
                }
                put_bits(a, start, len, v);
                ref_put(b, start, len, v);
                bad_put += (memcmp(a, b, 8) != 0) ? 1u : 0u;
                bad_get += (mehas_bits_get_(a, start, len) != ref_get(a, start, len)) ? 1u : 0u;
                bad_get += (mehas_bits_get_w_(mehas_le32_(&a[0]), mehas_le32_(&a[4]), start, len) != ref_get(a, start, len)) ? 1u : 0u;
                {
                    /* the signed word read times 2^k, for every k whose product fits int32 */
                    const uint32_t k = rnd() % (33u - len), raw = ref_get(a, start, len);
                    const int64_t sx = (len < 32u && (raw >> (len - 1u))) ? (int64_t)raw - ((int64_t)1 << len)
                                                                          : (int64_t)(int32_t)raw;
                    bad_sw += ((int64_t)mehas_bits_signed_w_(mehas_le32_(&a[0]), mehas_le32_(&a[4]), start, len, k) !=
                               sx * ((int64_t)1 << k)) ? 1u : 0u;
                }
                /* a signed field reads back as the value's low len bits, sign-extended */
                sv = get_signed(a, start, len);
                if (len < 32u) {
                    const uint32_t m = (1u << len) - 1u, raw = v & m;
                    const int64_t want = (raw >> (len - 1u)) ? (int64_t)raw - ((int64_t)1 << len) : (int64_t)raw;
                    bad_signed += ((int64_t)sv != want) ? 1u : 0u;
                    bad_signed += ((int64_t)mehas_bits_sign_extend_(v, len) != want) ? 1u : 0u;
                } else {
                    bad_signed += ((uint32_t)sv != v) ? 1u : 0u;
                    bad_signed += ((uint32_t)mehas_bits_sign_extend_(v, len) != v) ? 1u : 0u;
                }
                cases++;
            }
        }
    }
    CHECK_MSG(bad_put == 0u, "put_bits differs from the bitwise definition in %u of %u cases", bad_put, cases);
    CHECK_MSG(bad_get == 0u, "mehas_bits_get_ or _w_ differs from the bitwise definition in %u of %u cases", bad_get, cases);
    CHECK_MSG(bad_sw == 0u, "mehas_bits_signed_w_ differs from the sign-extended field times 2^k in %u of %u cases", bad_sw, cases);
    CHECK_MSG(bad_signed == 0u, "get_signed or mehas_bits_sign_extend_ differs in %u of %u cases", bad_signed, cases);
    {
        /* q_to_wire for every shift 0..16 and length 2..32: the int32 edges, the rounding ties
         * and saturation points around each, and random values */
        uint32_t k, bad_q = 0u, nq = 0u;
        for (k = 0u; k <= 16u; k++) {
            for (len = 2u; len <= 32u; len++) {
                const int64_t e[] = {INT32_MIN, INT32_MAX, 0, ((int64_t)1 << (len - 1u + k)), -((int64_t)1 << (len - 1u + k)),
                                     (k > 0u) ? ((int64_t)1 << (k - 1u)) : 1, (k > 0u) ? -((int64_t)1 << (k - 1u)) : -1};
                uint32_t j;
                int32_t d;
                for (j = 0u; j < sizeof e / sizeof e[0]; j++) {
                    for (d = -3; d <= 3; d++) {
                        const int64_t x = e[j] + d;
                        if (x >= INT32_MIN && x <= INT32_MAX) {
                            bad_q += (q_to_wire((int32_t)x, k, len) != ref_q_to_wire((int32_t)x, k, len)) ? 1u : 0u;
                            nq++;
                        }
                    }
                }
                for (j = 0u; j < 2000u; j++) {
                    const int32_t x = (int32_t)rnd();
                    bad_q += (q_to_wire(x, k, len) != ref_q_to_wire(x, k, len)) ? 1u : 0u;
                    nq++;
                }
            }
        }
        CHECK_MSG(bad_q == 0u, "q_to_wire differs from the int64 definition in %u of %u cases", bad_q, nq);
    }
    printf("test_proto_bits: %u cases (every start and length, 64 random frames each)\n", cases);
    return MTEST_SUMMARY("test_proto_bits");
}
