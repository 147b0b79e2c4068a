/* fuzz_param_file.c - libFuzzer harness: the Linux node's parameter file parser
 * (firmware/port/linux/mehas_param_file.c, mehas_param_file_parse: the loader behind --params
 * and RESTORE, from memory).
 *
 * Checks: a rejected file gives one line "<name>:<line>: ..." (or "<name>: ..."); an accepted
 * one gives values inside their documented ranges (every core parameter re-validates through
 * mehas_params_set, node parameters within docs/node.md's ranges), and SAVE then load gives
 * the same set back bit for bit (round trip through mehas_param_file_save).
 */
#include <string.h>
#include <unistd.h>

#include "fuzz_util.h"
#include "mehas_param_file.h"

static char path[64];

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    mehas_params_t p, p2, chk;
    mehas_node_cfg_t c, c2;
    char err[256];
    uint32_t id, k;
    memset(err, 'x', sizeof err);
    if (mehas_param_file_parse("p.txt", (const char *)data, size, &p, &c, err, sizeof err) != 0) {
        FZ_ASSERT(memchr(err, '\0', sizeof err) != NULL);
        FZ_ASSERT(strncmp(err, "p.txt:", 6) == 0 && strchr(err, '\n') == NULL);
        return 0;
    }
    FZ_ASSERT(c.heartbeat_period_ms >= 10u && c.heartbeat_period_ms <= 10000u);
    FZ_ASSERT(c.sup_timeout_ms <= 60000u && c.lockstep_wait_ms <= 60000u);
    FZ_ASSERT(c.sensor_timeout_ms >= 1u && c.sensor_timeout_ms <= 60000u);
    mehas_params_default(&chk);
    for (id = 0; id < (uint32_t)MEHAS_PARAM_COUNT; id++) {
        const mehas_param_info_t *info = mehas_param_info((mehas_param_id_t)id);
        for (k = 0; k < info->count; k++) {
            uint32_t v = 0u;
            FZ_ASSERT(mehas_params_get(&p, (mehas_param_id_t)id, k, &v) == MEHAS_OK);
            FZ_ASSERT(mehas_params_set(&chk, (mehas_param_id_t)id, k, v) == MEHAS_OK);
        }
    }
    /* round trip through the file SAVE writes */
    if (path[0] == '\0') (void)snprintf(path, sizeof path, "/tmp/mehas-fuzz-params.%ld", (long)getpid());
    FZ_ASSERT(mehas_param_file_save(path, &p, &c, err, sizeof err) == 0);
    FZ_ASSERT(mehas_param_file_load(path, &p2, &c2, err, sizeof err) == 0);
    FZ_ASSERT(memcmp(&p, &p2, sizeof p) == 0 && memcmp(&c, &c2, sizeof c) == 0);
    (void)unlink(path);
    return 0;
}
