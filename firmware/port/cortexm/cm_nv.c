/* cm_nv.c - the port's non-volatile record. The emulated boards give no flash controller the
 * port drives yet, so the record lives in a RAM section that startup never clears (.noinit):
 * it survives a reset, not a power cycle (docs/targets.md, known limits). A real board replaces
 * these two functions with its flash driver (erase the page, write, verify). */
#include "port.h"

#define NV_MAX 512u

__attribute__((section(".noinit"))) static uint8_t nv_data[NV_MAX];
__attribute__((section(".noinit"))) static uint32_t nv_len_tag; /* 0xA5A5xxxx: xxxx = length */

int mehas_port_nv_write(const uint8_t *data, uint32_t len)
{
    uint32_t i;
    if (len > NV_MAX) return MEHAS_ERR_ARG;
    for (i = 0; i < len; i++) nv_data[i] = data[i];
    nv_len_tag = 0xA5A50000u | len;
    return MEHAS_OK;
}

int mehas_port_nv_read(uint8_t *data, uint32_t len)
{
    uint32_t i;
    if ((nv_len_tag & 0xFFFF0000u) != 0xA5A50000u || (nv_len_tag & 0xFFFFu) != len) return MEHAS_ERR_STATE;
    for (i = 0; i < len; i++) data[i] = nv_data[i];
    return MEHAS_OK;
}
