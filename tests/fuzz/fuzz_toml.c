/* fuzz_toml.c - libFuzzer harness: the TOML subset parser (config/toml_lite.c) on the raw
 * input bytes (it takes a buffer and length, and must never read past it).
 *
 * Checks: an error is one line "line N: <problem>" with N inside the input; a parsed tree is
 * well formed (every value a known type, strings NUL-terminated at their length, lines inside
 * the input, array and key counts within the documented limits, tl_get finds each key, no
 * duplicate key in a table); tl_quote always gives a terminated line within its buffer; the
 * tree frees without a leak (LeakSanitizer).
 */
#include <string.h>

#include "fuzz_util.h"
#include "toml_lite.h"

static int n_lines;
static size_t n_elems;

static void check_quote(const char *s)
{
    char q[16];
    size_t i, len, n = strlen(s) % sizeof q + 1u; /* every buffer size from 1 on */
    memset(q, 'x', sizeof q);
    tl_quote(s, q, n);
    len = strlen(q);
    FZ_ASSERT(len < n);
    for (i = 0; i < len; i++) FZ_ASSERT((unsigned char)q[i] >= 0x20u && q[i] != 0x7F);
}

/* tables: nesting from [a.b.c.d] headers; arrays: nesting of array values. Each is limited to
 * TL_MAX_DEPTH on its own (a 4-deep array may sit in a 4-deep table). */
static void check_value(const tl_value_t *v, unsigned tables, unsigned arrays)
{
    size_t i;
    FZ_ASSERT(tables <= TL_MAX_DEPTH && arrays <= TL_MAX_DEPTH);
    FZ_ASSERT(v->line >= 1 && v->line <= n_lines);
    switch (v->type) {
    case TL_STRING:
        FZ_ASSERT(v->s != NULL && strlen(v->s) == v->s_len);
        check_quote(v->s);
        break;
    case TL_INTEGER:
    case TL_FLOAT:
        break;
    case TL_BOOLEAN:
        FZ_ASSERT(v->b == 0 || v->b == 1);
        break;
    case TL_ARRAY:
        FZ_ASSERT(v->n_items == 0u || v->items != NULL);
        n_elems += v->n_items;
        FZ_ASSERT(n_elems <= TL_MAX_ELEMENTS);
        for (i = 0; i < v->n_items; i++) check_value(&v->items[i], tables, arrays + 1u);
        break;
    case TL_TABLE:
        for (i = 0; i < v->n_kvs; i++) {
            const tl_kv_t *kv = v->kvs[i];
            FZ_ASSERT(kv != NULL && kv->key != NULL && kv->line >= 1 && kv->line <= n_lines);
            FZ_ASSERT(tl_get(v, kv->key) == &kv->val); /* the first with that key is the only one */
            check_quote(kv->key);
            check_value(&kv->val, kv->val.type == TL_TABLE ? tables + 1u : tables, arrays);
        }
        break;
    default:
        FZ_ASSERT(0);
    }
    FZ_ASSERT(strcmp(tl_type_name(v->type), "unknown") != 0);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char err[160];
    tl_value_t *root;
    size_t i;
    n_lines = 1;
    for (i = 0; i < size; i++) n_lines += data[i] == '\n';
    n_elems = 0u;
    memset(err, 'x', sizeof err);
    root = tl_parse((const char *)data, size, err, sizeof err);
    if (root == NULL) {
        int line = 0;
        FZ_ASSERT(memchr(err, '\0', sizeof err) != NULL);
        FZ_ASSERT(strchr(err, '\n') == NULL);
        FZ_ASSERT(sscanf(err, "line %d: ", &line) == 1 && line >= 1 && line <= n_lines);
        return 0;
    }
    FZ_ASSERT(root->type == TL_TABLE);
    check_value(root, 0u, 0u);
    FZ_ASSERT(tl_get(root, "") == NULL || tl_get(root, "")->line >= 1);
    tl_free(root);
    return 0;
}
