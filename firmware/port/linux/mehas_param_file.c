/* mehas_param_file.c - see mehas_param_file.h. */
#define _POSIX_C_SOURCE 200809L
#include "mehas_param_file.h"
#include "mehas_f32.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static const char *const node_names[] = {"heartbeat_period_ms", "sup_timeout_ms", "sensor_timeout_ms",
                                         "lockstep_wait_ms", "on_neighbour_loss"};

const char *mehas_param_name(uint32_t id)
{
    if (id < (uint32_t)MEHAS_PARAM_COUNT) {
        return mehas_param_info((mehas_param_id_t)id)->name;
    }
    if (id >= (uint32_t)MEHAS_NPARAM_HEARTBEAT_PERIOD_MS && id < (uint32_t)MEHAS_NPARAM_END) {
        return node_names[id - (uint32_t)MEHAS_NPARAM_HEARTBEAT_PERIOD_MS];
    }
    return NULL;
}

int mehas_param_lookup(const char *name, uint32_t *id)
{
    uint32_t i;
    for (i = 0; i < (uint32_t)MEHAS_PARAM_COUNT; i++) {
        if (strcmp(mehas_param_info((mehas_param_id_t)i)->name, name) == 0) {
            *id = i;
            return 0;
        }
    }
    for (i = (uint32_t)MEHAS_NPARAM_HEARTBEAT_PERIOD_MS; i < (uint32_t)MEHAS_NPARAM_END; i++) {
        if (strcmp(mehas_param_name(i), name) == 0) {
            *id = i;
            return 0;
        }
    }
    return -1;
}

/* Reads every line of fp (named path in messages) and closes it. */
static int load_stream(FILE *fp, const char *path, mehas_params_t *p, mehas_node_cfg_t *c, char *err, size_t err_len)
{
    char line[512];
    int lineno = 0;
    /* parse into a scratch node so the shared validation applies (mehas_node_param_write) */
    static mehas_node_t scratch;
    memset(&scratch, 0, sizeof scratch);
    mehas_params_default(&scratch.params);
    mehas_node_cfg_default(&scratch.cfg);
    scratch.state = MEHAS_NODE_IDLE;
    while (fgets(line, sizeof line, fp) != NULL) {
        char *s = line, *eq, *key, *val, *end, *br;
        uint32_t id, index = 0;
        double v;
        int rc;
        lineno++;
        if (strchr(line, '\n') == NULL && !feof(fp)) {
            snprintf(err, err_len, "%s:%d: line too long", path, lineno);
            fclose(fp);
            return -1;
        }
        s[strcspn(s, "#\r\n")] = '\0';
        while (isspace((unsigned char)*s)) s++;
        if (*s == '\0') continue;
        eq = strchr(s, '=');
        if (eq == NULL) {
            snprintf(err, err_len, "%s:%d: expected 'name = value'", path, lineno);
            fclose(fp);
            return -1;
        }
        *eq = '\0';
        key = s;
        val = eq + 1;
        end = key + strlen(key);
        while (end > key && isspace((unsigned char)end[-1])) *--end = '\0';
        br = strchr(key, '[');
        if (br != NULL) {
            char *e2;
            unsigned long ix = strtoul(br + 1, &e2, 10);
            if (e2 == br + 1 || *e2 != ']' || e2[1] != '\0' || ix >= 256) {
                snprintf(err, err_len, "%s:%d: %s: bad index", path, lineno, key);
                fclose(fp);
                return -1;
            }
            *br = '\0';
            index = (uint32_t)ix;
        }
        if (mehas_param_lookup(key, &id) != 0) {
            snprintf(err, err_len, "%s:%d: %s: unknown parameter", path, lineno, key);
            fclose(fp);
            return -1;
        }
        if (id == (uint32_t)MEHAS_PARAM_NODE_ID) {
            continue; /* the node id comes from --node */
        }
        v = strtod(val, &end);
        while (isspace((unsigned char)*end)) end++;
        if (end == val || *end != '\0' || !isfinite(v)) {
            snprintf(err, err_len, "%s:%d: %s: not a finite number", path, lineno, key);
            fclose(fp);
            return -1;
        }
        rc = mehas_node_param_write(&scratch, id, index, mehas_f32_bits(v));
        if (rc != MEHAS_OK) {
            snprintf(err, err_len, "%s:%d: %s = %s rejected: %s", path, lineno, key, val, mehas_err_str(rc));
            fclose(fp);
            return -1;
        }
    }
    fclose(fp);
    *p = scratch.params;
    *c = scratch.cfg;
    return 0;
}

int mehas_param_file_load(const char *path, mehas_params_t *p, mehas_node_cfg_t *c, char *err, size_t err_len)
{
    FILE *fp = fopen(path, "r");
    if (fp == NULL) {
        snprintf(err, err_len, "%s: cannot open: %s", path, strerror(errno));
        return -1;
    }
    return load_stream(fp, path, p, c, err, err_len);
}

int mehas_param_file_parse(const char *name, const char *text, size_t len, mehas_params_t *p, mehas_node_cfg_t *c,
                           char *err, size_t err_len)
{
    FILE *fp;
    if (len == 0u) text = "\n"; /* fmemopen takes no empty buffer; an empty file is one blank line */
    fp = fmemopen((void *)(uintptr_t)text, len == 0u ? 1u : len, "r");
    if (fp == NULL) {
        snprintf(err, err_len, "%s: cannot read: %s", name, strerror(errno));
        return -1;
    }
    return load_stream(fp, name, p, c, err, err_len);
}

int mehas_param_file_save(const char *path, const mehas_params_t *p, const mehas_node_cfg_t *c, char *err,
                          size_t err_len)
{
    char tmp[4096];
    FILE *fp;
    uint32_t id, k;
    static mehas_node_t scratch;
    memset(&scratch, 0, sizeof scratch);
    scratch.params = *p;
    scratch.cfg = *c;
    snprintf(tmp, sizeof tmp, "%s.tmp.%ld", path, (long)getpid());
    fp = fopen(tmp, "w");
    if (fp == NULL) {
        snprintf(err, err_len, "%s: cannot create: %s", tmp, strerror(errno));
        return -1;
    }
    fprintf(fp, "# mehas node parameters (written by SAVE)\n");
    for (id = 0; id < (uint32_t)MEHAS_NPARAM_END; id++) {
        const char *name = mehas_param_name(id);
        uint32_t count = 1, bits;
        if (name == NULL || id == (uint32_t)MEHAS_PARAM_NODE_ID) continue;
        if (id < (uint32_t)MEHAS_PARAM_COUNT) count = mehas_param_info((mehas_param_id_t)id)->count;
        for (k = 0; k < count; k++) {
            if (mehas_node_param_read(&scratch, id, k, &bits) != MEHAS_OK) continue;
            if (count > 1)
                fprintf(fp, "%s[%u] = %.9g\n", name, k, mehas_f32_value(bits));
            else
                fprintf(fp, "%s = %.9g\n", name, mehas_f32_value(bits));
        }
    }
    if (fclose(fp) != 0 || rename(tmp, path) != 0) {
        snprintf(err, err_len, "%s: cannot write: %s", path, strerror(errno));
        remove(tmp);
        return -1;
    }
    return 0;
}
