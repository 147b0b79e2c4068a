/* cm_nv.c - the port's non-volatile record slots (port.h: two slots, A and B). The emulated boards
 * give no flash controller the port drives yet, so the slots live in a RAM section that startup
 * never clears (.noinit): they survive a reset, not a power cycle (docs/targets.md, known limits).
 * A slot that was never written reads as erased flash (0xFF), as the loop's record format expects;
 * a power-on with garbage in .noinit is caught by the record's CRC-32. A real board replaces
 * these two functions with its flash driver (erase the slot's page, program, verify). */
#include "port.h"

#define NV_SLOTS 2u
#define NV_TAG 0xA5A5C3C3u /* the slot has been written since this RAM was last invalid */

__attribute__((section(".noinit"))) static uint8_t nv_data[NV_SLOTS][MEHAS_PORT_NV_SLOT_BYTES];
__attribute__((section(".noinit"))) static uint32_t nv_tag[NV_SLOTS];

int mehas_port_nv_write(uint8_t slot, const uint8_t *data, uint32_t len)
{
    uint32_t i;
    if (slot >= NV_SLOTS || len > MEHAS_PORT_NV_SLOT_BYTES || data == 0) return MEHAS_ERR_ARG;
    nv_tag[slot] = 0u; /* "erase" first: a cut from here on leaves the slot invalid or partial */
    for (i = 0; i < MEHAS_PORT_NV_SLOT_BYTES; i++) nv_data[slot][i] = 0xFFu;
    for (i = 0; i < len; i++) nv_data[slot][i] = data[i];
    nv_tag[slot] = NV_TAG;
    return MEHAS_OK;
}

int mehas_port_nv_read(uint8_t slot, uint8_t *data, uint32_t len)
{
    uint32_t i;
    if (slot >= NV_SLOTS || len > MEHAS_PORT_NV_SLOT_BYTES || data == 0) return MEHAS_ERR_ARG;
    for (i = 0; i < len; i++) data[i] = nv_tag[slot] == NV_TAG ? nv_data[slot][i] : 0xFFu;
    return MEHAS_OK;
}
