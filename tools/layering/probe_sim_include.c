/* probe_sim_include.c - must be REJECTED by tools/check_layering.sh (mk/layering.mk runs it):
 * a source that reaches a sim/ header, as a firmware file must never do. Never compiled. */
#include "sil_run.h"
