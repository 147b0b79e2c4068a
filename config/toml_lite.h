/* toml_lite.h - a strict parser for the TOML subset used by mehas scenario files.
 *
 * Host-side C99. Supported:
 *   - comments (#), blank lines, LF or CRLF line ends, UTF-8 (validated) in comments and strings;
 *   - [table] and [a.b] headers (bare or quoted key components, at most TL_MAX_DEPTH of them);
 *   - `key = value` with a bare key (A-Za-z0-9_-) or a quoted key ("basic" or 'literal');
 *   - values: integer (decimal, optional sign, underscores between digits), float (fraction and/or
 *     exponent, underscores between digits, inf / nan with optional sign), basic "strings" with the
 *     escapes \b \t \n \f \r \" \\ \uXXXX \UXXXXXXXX, 'literal strings', true / false, and arrays of
 *     these (possibly nested up to TL_MAX_DEPTH, possibly spanning lines, trailing comma allowed,
 *     comments allowed between elements).
 * Rejected with an error: duplicate keys, duplicate [table] headers, a header naming a key that holds
 * a value, dotted keys on the left of `=`, inline tables, arrays of tables, multi-line strings,
 * dates / times, hex / octal / binary integers, leading zeros, integers outside 64 bits, floats that
 * overflow a double, NUL bytes and other control characters, invalid UTF-8.
 * Every error is reported as "line N: <problem>" and the parser never reads past `len`.
 */
#ifndef MEHAS_TOML_LITE_H
#define MEHAS_TOML_LITE_H

#include <stddef.h>

#define TL_MAX_DEPTH 4u          /* array nesting and number of components in a [a.b] header */
#define TL_MAX_ELEMENTS 65536u   /* array elements in the whole document */
#define TL_MAX_KEYS 4096u        /* keys (including table names) in the whole document */
#define TL_MAX_INPUT 1048576u    /* bytes of input */

typedef enum {
    TL_STRING = 0,
    TL_INTEGER = 1,
    TL_FLOAT = 2,
    TL_BOOLEAN = 3,
    TL_ARRAY = 4,
    TL_TABLE = 5
} tl_type_t;

typedef struct tl_value tl_value_t;
typedef struct tl_kv tl_kv_t;

struct tl_value {
    tl_type_t type;
    int line;                 /* 1-based line where the value (or table header) starts */
    /* TL_INTEGER */
    long long i;
    /* TL_FLOAT */
    double f;
    /* TL_BOOLEAN */
    int b;
    /* TL_STRING: NUL-terminated UTF-8, never contains NUL */
    char *s;
    size_t s_len;
    /* TL_ARRAY */
    tl_value_t *items;
    size_t n_items;
    /* TL_TABLE: entries in file order */
    tl_kv_t **kvs;
    size_t n_kvs;
    size_t cap_kvs;
    int defined;              /* table: 1 once defined by a header (or the root), 0 if implicit */
};

struct tl_kv {
    char *key;                /* NUL-terminated */
    int line;                 /* line of the key (or of the header that created the table) */
    tl_value_t val;
};

/* Parses text[0..len). Returns the root table, or NULL with "line N: <problem>" in err
 * (truncated to err_len; err may be NULL). Free the result with tl_free. */
tl_value_t *tl_parse(const char *text, size_t len, char *err, size_t err_len);

/* Frees a tree returned by tl_parse (NULL is fine). */
void tl_free(tl_value_t *root);

/* The value of `key` in table `table`, or NULL (also when table is NULL or not a table). */
const tl_value_t *tl_get(const tl_value_t *table, const char *key);

/* Copies s into out (size n > 0) for a one-line message: control characters become \xHH and a
 * long value is cut, ending in "...". */
void tl_quote(const char *s, char *out, size_t n);

/* "string", "integer", "float", "boolean", "array", "table". */
const char *tl_type_name(tl_type_t type);

#endif /* MEHAS_TOML_LITE_H */
