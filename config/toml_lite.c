/* toml_lite.c - strict parser for the TOML subset described in toml_lite.h. */
#include "toml_lite.h"

#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define TL_MAX_TOKEN 128u

typedef struct {
    const unsigned char *p;
    const unsigned char *end;
    int line;
    size_t n_elements;
    size_t n_keys;
    char *err;
    size_t err_len;
    int failed;
} tl_parser_t;

typedef struct {
    char *d;
    size_t n;
    size_t cap;
} tl_buf_t;

static int tl_fail(tl_parser_t *ps, const char *fmt, ...)
{
    if (!ps->failed) {
        ps->failed = 1;
        if (ps->err != NULL && ps->err_len > 0) {
            va_list ap;
            int n = snprintf(ps->err, ps->err_len, "line %d: ", ps->line);
            if (n >= 0 && (size_t)n < ps->err_len) {
                va_start(ap, fmt);
                (void)vsnprintf(ps->err + n, ps->err_len - (size_t)n, fmt, ap);
                va_end(ap);
            }
        }
    }
    return -1;
}

static int tl_buf_push(tl_parser_t *ps, tl_buf_t *b, char c)
{
    if (b->n + 1 >= b->cap) {
        size_t ncap = b->cap ? b->cap * 2 : 32;
        char *nd;
        if (ncap > TL_MAX_INPUT + 16) return tl_fail(ps, "string too long");
        nd = (char *)realloc(b->d, ncap);
        if (nd == NULL) return tl_fail(ps, "out of memory");
        b->d = nd;
        b->cap = ncap;
    }
    b->d[b->n++] = c;
    b->d[b->n] = '\0';
    return 0;
}

static char *tl_buf_take(tl_parser_t *ps, tl_buf_t *b)
{
    if (b->d == NULL) {
        b->d = (char *)malloc(1);
        if (b->d == NULL) {
            (void)tl_fail(ps, "out of memory");
            return NULL;
        }
        b->d[0] = '\0';
    }
    return b->d;
}

static int at_end(const tl_parser_t *ps) { return ps->p >= ps->end; }
static int peek(const tl_parser_t *ps) { return at_end(ps) ? -1 : (int)*ps->p; }
static int peek_at(const tl_parser_t *ps, size_t k)
{
    return (size_t)(ps->end - ps->p) > k ? (int)ps->p[k] : -1;
}

static int is_digit(int c) { return c >= '0' && c <= '9'; }
static int is_bare_key_char(int c)
{
    return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || is_digit(c) || c == '_' || c == '-';
}
static int is_token_char(int c)
{
    return is_bare_key_char(c) || c == '+' || c == '.' || c == ':';
}

/* Length of a valid UTF-8 sequence starting at s (non-ASCII lead byte), 0 if invalid. */
static size_t utf8_len(const unsigned char *s, const unsigned char *end)
{
    unsigned c = s[0];
    unsigned long cp;
    size_t n, k;
    if (c >= 0xC2u && c <= 0xDFu) { n = 2; cp = c & 0x1Fu; }
    else if (c >= 0xE0u && c <= 0xEFu) { n = 3; cp = c & 0x0Fu; }
    else if (c >= 0xF0u && c <= 0xF4u) { n = 4; cp = c & 0x07u; }
    else return 0;
    if ((size_t)(end - s) < n) return 0;
    for (k = 1; k < n; k++) {
        if ((s[k] & 0xC0u) != 0x80u) return 0;
        cp = (cp << 6) | (unsigned long)(s[k] & 0x3Fu);
    }
    if (n == 3 && (cp < 0x800ul || (cp >= 0xD800ul && cp <= 0xDFFFul))) return 0;
    if (n == 4 && (cp < 0x10000ul || cp > 0x10FFFFul)) return 0;
    return n;
}

static void skip_ws(tl_parser_t *ps)
{
    while (!at_end(ps) && (*ps->p == ' ' || *ps->p == '\t')) ps->p++;
}

/* At '#': consumes the comment up to (not including) the line end. */
static int skip_comment(tl_parser_t *ps)
{
    ps->p++;
    while (!at_end(ps)) {
        unsigned c = *ps->p;
        if (c == '\n' || (c == '\r' && peek_at(ps, 1) == '\n')) return 0;
        if (c == 0) return tl_fail(ps, "NUL byte in comment");
        if ((c < 0x20u && c != '\t') || c == 0x7Fu) return tl_fail(ps, "control character 0x%02X in comment", c);
        if (c >= 0x80u) {
            size_t n = utf8_len(ps->p, ps->end);
            if (n == 0) return tl_fail(ps, "invalid UTF-8 in comment");
            ps->p += n;
        } else {
            ps->p++;
        }
    }
    return 0;
}

/* Consumes a line end if present; returns 1 if one was consumed, 0 if none, -1 on a lone CR. */
static int eat_newline(tl_parser_t *ps)
{
    if (peek(ps) == '\n') { ps->p++; ps->line++; return 1; }
    if (peek(ps) == '\r') {
        if (peek_at(ps, 1) == '\n') { ps->p += 2; ps->line++; return 1; }
        return tl_fail(ps, "carriage return without line feed");
    }
    return 0;
}

/* After a header or a key/value: whitespace, optional comment, then a line end or end of input. */
static int expect_line_end(tl_parser_t *ps, const char *what)
{
    int r;
    skip_ws(ps);
    if (peek(ps) == '#' && skip_comment(ps) != 0) return -1;
    if (at_end(ps)) return 0;
    r = eat_newline(ps);
    if (r < 0) return -1;
    if (r == 0) {
        int c = peek(ps);
        if (c >= 0x20 && c < 0x7F) return tl_fail(ps, "unexpected '%c' after %s", c, what);
        return tl_fail(ps, "unexpected byte 0x%02X after %s", (unsigned)c, what);
    }
    return 0;
}

/* Whitespace, comments and line ends (inside arrays). */
static int skip_ws_nl(tl_parser_t *ps)
{
    for (;;) {
        int r;
        skip_ws(ps);
        if (peek(ps) == '#') {
            if (skip_comment(ps) != 0) return -1;
            continue;
        }
        r = eat_newline(ps);
        if (r < 0) return -1;
        if (r == 0) return 0;
    }
}

static int hex_val(int c)
{
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

static int push_utf8(tl_parser_t *ps, tl_buf_t *b, unsigned long cp)
{
    if (cp < 0x80ul) return tl_buf_push(ps, b, (char)cp);
    if (cp < 0x800ul) {
        if (tl_buf_push(ps, b, (char)(0xC0ul | (cp >> 6))) != 0) return -1;
        return tl_buf_push(ps, b, (char)(0x80ul | (cp & 0x3Ful)));
    }
    if (cp < 0x10000ul) {
        if (tl_buf_push(ps, b, (char)(0xE0ul | (cp >> 12))) != 0) return -1;
        if (tl_buf_push(ps, b, (char)(0x80ul | ((cp >> 6) & 0x3Ful))) != 0) return -1;
        return tl_buf_push(ps, b, (char)(0x80ul | (cp & 0x3Ful)));
    }
    if (tl_buf_push(ps, b, (char)(0xF0ul | (cp >> 18))) != 0) return -1;
    if (tl_buf_push(ps, b, (char)(0x80ul | ((cp >> 12) & 0x3Ful))) != 0) return -1;
    if (tl_buf_push(ps, b, (char)(0x80ul | ((cp >> 6) & 0x3Ful))) != 0) return -1;
    return tl_buf_push(ps, b, (char)(0x80ul | (cp & 0x3Ful)));
}

/* At the opening quote (" or '). Parses a single-line basic or literal string into b. */
static int parse_string(tl_parser_t *ps, tl_buf_t *b)
{
    unsigned q = *ps->p;
    if (peek_at(ps, 1) == (int)q && peek_at(ps, 2) == (int)q)
        return tl_fail(ps, "multi-line strings are not supported");
    ps->p++;
    for (;;) {
        unsigned c;
        if (at_end(ps) || *ps->p == '\n' || *ps->p == '\r') return tl_fail(ps, "unterminated string");
        c = *ps->p;
        if (c == q) { ps->p++; break; }
        if (c == 0) return tl_fail(ps, "NUL byte in string");
        if ((c < 0x20u && c != '\t') || c == 0x7Fu) return tl_fail(ps, "control character 0x%02X in string", c);
        if (c >= 0x80u) {
            size_t n = utf8_len(ps->p, ps->end), k;
            if (n == 0) return tl_fail(ps, "invalid UTF-8 in string");
            for (k = 0; k < n; k++)
                if (tl_buf_push(ps, b, (char)ps->p[k]) != 0) return -1;
            ps->p += n;
            continue;
        }
        if (c == '\\' && q == '"') {
            int e = peek_at(ps, 1);
            char out = 0;
            ps->p += 2;
            switch (e) {
            case 'b': out = '\b'; break;
            case 't': out = '\t'; break;
            case 'n': out = '\n'; break;
            case 'f': out = '\f'; break;
            case 'r': out = '\r'; break;
            case '"': out = '"'; break;
            case '\\': out = '\\'; break;
            case 'u':
            case 'U': {
                size_t nd = e == 'u' ? 4u : 8u, k;
                unsigned long cp = 0;
                for (k = 0; k < nd; k++) {
                    int h = hex_val(peek(ps));
                    if (h < 0) return tl_fail(ps, "bad \\%c escape: expected %u hex digits", e, (unsigned)nd);
                    cp = cp * 16ul + (unsigned long)h;
                    ps->p++;
                }
                if (cp == 0) return tl_fail(ps, "\\u0000 (NUL) in string is not supported");
                if ((cp >= 0xD800ul && cp <= 0xDFFFul) || cp > 0x10FFFFul)
                    return tl_fail(ps, "escape is not a Unicode scalar value");
                if (push_utf8(ps, b, cp) != 0) return -1;
                continue;
            }
            default:
                if (e >= 0x20 && e < 0x7F) return tl_fail(ps, "unknown escape \\%c", e);
                return tl_fail(ps, "unknown escape sequence");
            }
            if (tl_buf_push(ps, b, out) != 0) return -1;
            continue;
        }
        if (tl_buf_push(ps, b, (char)c) != 0) return -1;
        ps->p++;
    }
    return 0;
}

/* One key component: bare or quoted. Returns a malloc'd string or NULL on error. */
static char *parse_key(tl_parser_t *ps)
{
    tl_buf_t b = {NULL, 0, 0};
    int c = peek(ps);
    if (c == '"' || c == '\'') {
        if (parse_string(ps, &b) != 0) {
            free(b.d);
            return NULL;
        }
    } else if (is_bare_key_char(c)) {
        while (is_bare_key_char(peek(ps))) {
            if (tl_buf_push(ps, &b, (char)*ps->p) != 0) {
                free(b.d);
                return NULL;
            }
            ps->p++;
        }
    } else {
        if (c < 0) (void)tl_fail(ps, "expected a key, got end of input");
        else if (c == '\n' || c == '\r') (void)tl_fail(ps, "expected a key, got end of line");
        else if (c >= 0x20 && c < 0x7F) (void)tl_fail(ps, "expected a key, got '%c'", c);
        else (void)tl_fail(ps, "expected a key, got byte 0x%02X", (unsigned)c);
        return NULL;
    }
    return tl_buf_take(ps, &b);
}

static void free_value(tl_value_t *v);

static void free_value(tl_value_t *v)
{
    size_t k;
    switch (v->type) {
    case TL_STRING: free(v->s); break;
    case TL_ARRAY:
        for (k = 0; k < v->n_items; k++) free_value(&v->items[k]);
        free(v->items);
        break;
    case TL_TABLE:
        for (k = 0; k < v->n_kvs; k++) {
            free(v->kvs[k]->key);
            free_value(&v->kvs[k]->val);
            free(v->kvs[k]);
        }
        free(v->kvs);
        break;
    case TL_INTEGER:
    case TL_FLOAT:
    case TL_BOOLEAN:
    default: break;
    }
    memset(v, 0, sizeof *v);
}

static tl_kv_t *find_kv(const tl_value_t *t, const char *key)
{
    size_t k;
    for (k = 0; k < t->n_kvs; k++)
        if (strcmp(t->kvs[k]->key, key) == 0) return t->kvs[k];
    return NULL;
}

/* Adds key (copied) to table t, taking ownership of *val (zeroed on return either way). */
static tl_kv_t *add_kv(tl_parser_t *ps, tl_value_t *t, const char *key, int line, tl_value_t *val)
{
    tl_kv_t *kv;
    size_t klen = strlen(key);
    if (ps->n_keys >= TL_MAX_KEYS) {
        free_value(val);
        (void)tl_fail(ps, "too many keys (limit %u)", TL_MAX_KEYS);
        return NULL;
    }
    if (t->n_kvs == t->cap_kvs) {
        size_t ncap = t->cap_kvs ? t->cap_kvs * 2 : 8;
        tl_kv_t **nk = (tl_kv_t **)realloc(t->kvs, ncap * sizeof *nk);
        if (nk == NULL) {
            free_value(val);
            (void)tl_fail(ps, "out of memory");
            return NULL;
        }
        t->kvs = nk;
        t->cap_kvs = ncap;
    }
    kv = (tl_kv_t *)malloc(sizeof *kv);
    if (kv != NULL) {
        kv->key = (char *)malloc(klen + 1);
        if (kv->key == NULL) {
            free(kv);
            kv = NULL;
        }
    }
    if (kv == NULL) {
        free_value(val);
        (void)tl_fail(ps, "out of memory");
        return NULL;
    }
    memcpy(kv->key, key, klen + 1);
    kv->line = line;
    kv->val = *val;
    memset(val, 0, sizeof *val);
    t->kvs[t->n_kvs++] = kv;
    ps->n_keys++;
    return kv;
}

static int parse_value(tl_parser_t *ps, tl_value_t *out, unsigned depth);

static int parse_array(tl_parser_t *ps, tl_value_t *out, unsigned depth)
{
    size_t cap = 0;
    out->type = TL_ARRAY;
    out->items = NULL;
    out->n_items = 0;
    if (depth >= TL_MAX_DEPTH) return tl_fail(ps, "arrays nested deeper than %u", TL_MAX_DEPTH);
    ps->p++; /* '[' */
    for (;;) {
        tl_value_t item;
        if (skip_ws_nl(ps) != 0) goto fail;
        if (at_end(ps)) { (void)tl_fail(ps, "unterminated array"); goto fail; }
        if (*ps->p == ']') { ps->p++; return 0; }
        memset(&item, 0, sizeof item);
        if (parse_value(ps, &item, depth + 1) != 0) goto fail;
        if (ps->n_elements >= TL_MAX_ELEMENTS) {
            free_value(&item);
            (void)tl_fail(ps, "too many array elements (limit %u)", TL_MAX_ELEMENTS);
            goto fail;
        }
        if (out->n_items == cap) {
            size_t ncap = cap ? cap * 2 : 4;
            tl_value_t *ni = (tl_value_t *)realloc(out->items, ncap * sizeof *ni);
            if (ni == NULL) {
                free_value(&item);
                (void)tl_fail(ps, "out of memory");
                goto fail;
            }
            out->items = ni;
            cap = ncap;
        }
        out->items[out->n_items++] = item;
        ps->n_elements++;
        if (skip_ws_nl(ps) != 0) goto fail;
        if (at_end(ps)) { (void)tl_fail(ps, "unterminated array"); goto fail; }
        if (*ps->p == ',') { ps->p++; continue; }
        if (*ps->p == ']') { ps->p++; return 0; }
        if (*ps->p >= 0x20 && *ps->p < 0x7F) (void)tl_fail(ps, "expected ',' or ']' in array, got '%c'", *ps->p);
        else (void)tl_fail(ps, "expected ',' or ']' in array");
        goto fail;
    }
fail:
    free_value(out);
    return -1;
}

/* Checks digits with single underscores between digits, starting at t[*i]. Returns the digit
 * count (0 if none / malformed). */
static size_t scan_digits(const char *t, size_t n, size_t *i, int *bad)
{
    size_t count = 0;
    if (*i >= n || !is_digit((unsigned char)t[*i])) return 0;
    while (*i < n) {
        if (is_digit((unsigned char)t[*i])) { count++; (*i)++; }
        else if (t[*i] == '_') {
            if (*i + 1 >= n || !is_digit((unsigned char)t[*i + 1])) { *bad = 1; return count; }
            (*i)++;
        } else break;
    }
    return count;
}

static int parse_scalar_token(tl_parser_t *ps, tl_value_t *out)
{
    char tok[TL_MAX_TOKEN + 1];
    char clean[TL_MAX_TOKEN + 1];
    size_t n = 0, i = 0, j, nint;
    int is_float = 0, bad = 0;
    const char *rest;
    while (!at_end(ps) && is_token_char(*ps->p)) {
        if (n >= TL_MAX_TOKEN) return tl_fail(ps, "value too long");
        tok[n++] = (char)*ps->p++;
    }
    tok[n] = '\0';
    if (n == 0) {
        int c = peek(ps);
        if (c < 0) return tl_fail(ps, "expected a value, got end of input");
        if (c == '\n' || c == '\r') return tl_fail(ps, "expected a value, got end of line");
        if (c == '{') return tl_fail(ps, "inline tables are not supported");
        if (c >= 0x20 && c < 0x7F) return tl_fail(ps, "expected a value, got '%c'", c);
        return tl_fail(ps, "expected a value, got byte 0x%02X", (unsigned)c);
    }
    if (strcmp(tok, "true") == 0 || strcmp(tok, "false") == 0) {
        out->type = TL_BOOLEAN;
        out->b = tok[0] == 't';
        return 0;
    }
    if (tok[0] == '+' || tok[0] == '-') i = 1;
    rest = tok + i;
    if (strcmp(rest, "inf") == 0) {
        out->type = TL_FLOAT;
        out->f = tok[0] == '-' ? -INFINITY : INFINITY;
        return 0;
    }
    if (strcmp(rest, "nan") == 0) {
        out->type = TL_FLOAT;
        out->f = NAN;
        return 0;
    }
    nint = scan_digits(tok, n, &i, &bad);
    if (nint == 0 || bad) return tl_fail(ps, "invalid value '%s'", tok);
    {
        size_t first = (tok[0] == '+' || tok[0] == '-') ? 1u : 0u;
        if (tok[first] == '0' && nint > 1) return tl_fail(ps, "leading zeros are not allowed: '%s'", tok);
    }
    if (i < n && tok[i] == '.') {
        i++;
        if (scan_digits(tok, n, &i, &bad) == 0 || bad) return tl_fail(ps, "invalid value '%s'", tok);
        is_float = 1;
    }
    if (i < n && (tok[i] == 'e' || tok[i] == 'E')) {
        i++;
        if (i < n && (tok[i] == '+' || tok[i] == '-')) i++;
        if (scan_digits(tok, n, &i, &bad) == 0 || bad) return tl_fail(ps, "invalid value '%s'", tok);
        is_float = 1;
    }
    if (i != n) {
        if (strchr(tok, ':') != NULL || (n >= 5 && tok[4] == '-' && is_digit((unsigned char)tok[0])))
            return tl_fail(ps, "dates and times are not supported: '%s'", tok);
        return tl_fail(ps, "invalid value '%s'", tok);
    }
    for (i = 0, j = 0; i < n; i++)
        if (tok[i] != '_') clean[j++] = tok[i];
    clean[j] = '\0';
    errno = 0;
    if (is_float) {
        char *endp = NULL;
        double f = strtod(clean, &endp);
        if (endp == NULL || *endp != '\0') return tl_fail(ps, "invalid float '%s'", tok);
        if (errno == ERANGE && fabs(f) > 1.0) return tl_fail(ps, "float out of range: '%s'", tok);
        out->type = TL_FLOAT;
        out->f = f;
    } else {
        char *endp = NULL;
        long long v = strtoll(clean, &endp, 10);
        if (endp == NULL || *endp != '\0') return tl_fail(ps, "invalid integer '%s'", tok);
        if (errno == ERANGE) return tl_fail(ps, "integer out of range: '%s'", tok);
        out->type = TL_INTEGER;
        out->i = v;
    }
    return 0;
}

static int parse_value(tl_parser_t *ps, tl_value_t *out, unsigned depth)
{
    int c = peek(ps);
    memset(out, 0, sizeof *out);
    out->line = ps->line;
    if (c == '"' || c == '\'') {
        tl_buf_t b = {NULL, 0, 0};
        if (parse_string(ps, &b) != 0) {
            free(b.d);
            return -1;
        }
        out->type = TL_STRING;
        out->s_len = b.n;
        out->s = tl_buf_take(ps, &b);
        if (out->s == NULL) return -1;
        return 0;
    }
    if (c == '[') return parse_array(ps, out, depth);
    if (c == '{') return tl_fail(ps, "inline tables are not supported");
    return parse_scalar_token(ps, out);
}

/* At '['. Parses a [a.b] header and makes the named table current. */
static int parse_header(tl_parser_t *ps, tl_value_t *root, tl_value_t **current)
{
    char *keys[TL_MAX_DEPTH];
    size_t nk = 0, k;
    int rc = -1, line = ps->line;
    tl_value_t *t = root;
    ps->p++;
    if (peek(ps) == '[') return tl_fail(ps, "arrays of tables ([[...]]) are not supported");
    for (;;) {
        skip_ws(ps);
        if (nk >= TL_MAX_DEPTH) {
            (void)tl_fail(ps, "table header has more than %u components", TL_MAX_DEPTH);
            goto done;
        }
        keys[nk] = parse_key(ps);
        if (keys[nk] == NULL) goto done;
        nk++;
        skip_ws(ps);
        if (peek(ps) == '.') { ps->p++; continue; }
        if (peek(ps) == ']') { ps->p++; break; }
        (void)tl_fail(ps, "expected '.' or ']' in table header");
        goto done;
    }
    if (expect_line_end(ps, "table header") != 0) goto done;
    for (k = 0; k < nk; k++) {
        tl_kv_t *kv = find_kv(t, keys[k]);
        if (kv == NULL) {
            tl_value_t nt;
            memset(&nt, 0, sizeof nt);
            nt.type = TL_TABLE;
            nt.line = line;
            nt.defined = k + 1 == nk;
            kv = add_kv(ps, t, keys[k], line, &nt);
            if (kv == NULL) goto done;
        } else if (kv->val.type != TL_TABLE) {
            char shown[72];
            tl_quote(keys[k], shown, sizeof shown);
            ps->line = line;
            (void)tl_fail(ps, "'%s' is already a %s (line %d), not a table", shown,
                          tl_type_name(kv->val.type), kv->line);
            goto done;
        } else if (k + 1 == nk) {
            if (kv->val.defined) {
                char shown[72];
                tl_quote(keys[k], shown, sizeof shown);
                ps->line = line;
                (void)tl_fail(ps, "duplicate table '%s' (first defined on line %d)", shown, kv->val.line);
                goto done;
            }
            kv->val.defined = 1;
            kv->val.line = line;
        }
        t = &kv->val;
    }
    *current = t;
    rc = 0;
done:
    for (k = 0; k < nk; k++) free(keys[k]);
    return rc;
}

/* key = value */
static int parse_keyval(tl_parser_t *ps, tl_value_t *table)
{
    int line = ps->line;
    tl_value_t val;
    tl_kv_t *prev;
    char *key = parse_key(ps);
    if (key == NULL) return -1;
    skip_ws(ps);
    if (peek(ps) == '.') {
        free(key);
        return tl_fail(ps, "dotted keys are not supported; use a [table] header");
    }
    if (peek(ps) != '=') {
        char shown[72];
        tl_quote(key, shown, sizeof shown);
        (void)tl_fail(ps, "expected '=' after key '%s'", shown);
        free(key);
        return -1;
    }
    ps->p++;
    skip_ws(ps);
    if (parse_value(ps, &val, 0) != 0) {
        free(key);
        return -1;
    }
    if (expect_line_end(ps, "value") != 0) {
        free_value(&val);
        free(key);
        return -1;
    }
    prev = find_kv(table, key);
    if (prev != NULL) {
        char shown[72];
        tl_quote(key, shown, sizeof shown);
        ps->line = line;
        (void)tl_fail(ps, "duplicate key '%s' (first defined on line %d)", shown, prev->line);
        free_value(&val);
        free(key);
        return -1;
    }
    prev = add_kv(ps, table, key, line, &val);
    free(key);
    return prev == NULL ? -1 : 0;
}

tl_value_t *tl_parse(const char *text, size_t len, char *err, size_t err_len)
{
    tl_parser_t ps;
    tl_value_t *root, *current;
    if (err != NULL && err_len > 0) err[0] = '\0';
    memset(&ps, 0, sizeof ps);
    ps.line = 1;
    ps.err = err;
    ps.err_len = err_len;
    if (text == NULL) {
        (void)tl_fail(&ps, "no input");
        return NULL;
    }
    if (len > TL_MAX_INPUT) {
        (void)tl_fail(&ps, "input larger than %u bytes", TL_MAX_INPUT);
        return NULL;
    }
    ps.p = (const unsigned char *)text;
    ps.end = ps.p + len;
    root = (tl_value_t *)calloc(1, sizeof *root);
    if (root == NULL) {
        (void)tl_fail(&ps, "out of memory");
        return NULL;
    }
    root->type = TL_TABLE;
    root->line = 1;
    root->defined = 1;
    current = root;
    /* optional UTF-8 byte order mark */
    if (len >= 3 && ps.p[0] == 0xEFu && ps.p[1] == 0xBBu && ps.p[2] == 0xBFu) ps.p += 3;
    while (!at_end(&ps)) {
        int r;
        skip_ws(&ps);
        if (at_end(&ps)) break;
        if (*ps.p == '#') {
            if (skip_comment(&ps) != 0) goto fail;
            continue;
        }
        r = eat_newline(&ps);
        if (r < 0) goto fail;
        if (r > 0) continue;
        if (*ps.p == '[') {
            if (parse_header(&ps, root, &current) != 0) goto fail;
        } else {
            if (parse_keyval(&ps, current) != 0) goto fail;
        }
    }
    return root;
fail:
    tl_free(root);
    return NULL;
}

void tl_free(tl_value_t *root)
{
    if (root == NULL) return;
    free_value(root);
    free(root);
}

const tl_value_t *tl_get(const tl_value_t *table, const char *key)
{
    const tl_kv_t *kv;
    if (table == NULL || table->type != TL_TABLE || key == NULL) return NULL;
    kv = find_kv(table, key);
    return kv ? &kv->val : NULL;
}

void tl_quote(const char *s, char *out, size_t n)
{
    size_t used = 0, i;
    if (out == NULL || n == 0) return;
    out[0] = '\0';
    if (s == NULL) return;
    for (i = 0; s[i] != '\0'; i++) {
        unsigned char ch = (unsigned char)s[i];
        if (used + 8 > n) {
            /* do not leave a partial UTF-8 sequence before the ellipsis */
            while (used > 0 && ((unsigned char)out[used - 1] & 0xC0u) == 0x80u) used--;
            if (used > 0 && (unsigned char)out[used - 1] >= 0xC0u) used--;
            if (n - used >= 4) memcpy(out + used, "...", 4);
            else out[used] = '\0';
            return;
        }
        if (ch < 0x20u || ch == 0x7Fu) {
            int w = snprintf(out + used, n - used, "\\x%02X", (unsigned)ch);
            if (w > 0) used += (size_t)w;
        } else {
            out[used++] = (char)ch;
        }
        out[used] = '\0';
    }
}

const char *tl_type_name(tl_type_t type)
{
    switch (type) {
    case TL_STRING: return "string";
    case TL_INTEGER: return "integer";
    case TL_FLOAT: return "float";
    case TL_BOOLEAN: return "boolean";
    case TL_ARRAY: return "array";
    case TL_TABLE: return "table";
    default: return "unknown";
    }
}
