/* mehas_param_file.h - parameter files for the Linux node: the storage behind SAVE/RESTORE and
 * the format `mehas design` writes (docs/node.md).
 *
 *   # comment
 *   theta1 = 500
 *   kp0 = -600
 *   nbr_id[0] = 2
 *   nbr_weight[0] = 1
 *   sup_timeout_ms = 500
 *
 * Names are the core's parameter names (mehas_param_info) and the node's (heartbeat_period_ms,
 * sup_timeout_ms, sensor_timeout_ms, lockstep_wait_ms). Values are decimal numbers; they pass
 * through the same validation as a CAN write. Keys not given keep their default.
 */
#ifndef MEHAS_PARAM_FILE_H
#define MEHAS_PARAM_FILE_H

#include <stddef.h>
#include "mehas/mehas.h"
#include "mehas_node.h"

/* Loads path into p/c (starting from defaults). Returns 0, or -1 with "path:line: problem". */
int mehas_param_file_load(const char *path, mehas_params_t *p, mehas_node_cfg_t *c, char *err, size_t err_len);

/* The same from text[0..len) in memory (name is used in messages, as path is above). */
int mehas_param_file_parse(const char *name, const char *text, size_t len, mehas_params_t *p, mehas_node_cfg_t *c,
                           char *err, size_t err_len);

/* Writes every parameter (atomically: temp file + rename). Returns 0 or -1 with a message. */
int mehas_param_file_save(const char *path, const mehas_params_t *p, const mehas_node_cfg_t *c, char *err,
                          size_t err_len);

/* Name <-> id for node parameters and core parameters. Returns -1 when unknown. */
int mehas_param_lookup(const char *name, uint32_t *id);
const char *mehas_param_name(uint32_t id);

#endif
