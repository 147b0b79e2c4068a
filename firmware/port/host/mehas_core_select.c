/* mehas_core_select.c - run-time choice of the numeric build, and error texts (host only). */
#include <string.h>
#include "mehas_core_vt.h"

const mehas_core_vt_t *mehas_core_by_name(const char *name)
{
    if (name == NULL) {
        return NULL;
    }
    if (strcmp(name, "float") == 0) {
        return &mehas_core_float;
    }
    if (strcmp(name, "fixed") == 0) {
        return &mehas_core_fixed;
    }
    return NULL;
}

const char *mehas_err_str(int err)
{
    switch (err) {
    case MEHAS_OK: return "ok";
    case MEHAS_ERR_ARG: return "bad argument";
    case MEHAS_ERR_PARAM_ID: return "unknown parameter";
    case MEHAS_ERR_RANGE: return "value out of range";
    case MEHAS_ERR_NOT_FINITE: return "value not finite";
    case MEHAS_ERR_NOT_INTEGER: return "value must be an integer";
    case MEHAS_ERR_STATE: return "not allowed in this state";
    case MEHAS_ERR_CONFIG: return "parameter set inconsistent";
    case MEHAS_ERR_UNKNOWN_NODE: return "unknown node";
    default: return "unknown error";
    }
}
