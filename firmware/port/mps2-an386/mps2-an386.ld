/* mps2-an386.ld - MPS2+ AN386: 4 MB code SRAM at 0 (the image), 4 MB SRAM at 0x20000000. The
 * last word of RAM is the node-id strap (cm_sys.h), set by the boot environment. */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 4M
}
__cm_strap = 0x203FFFFC;
INCLUDE cm_sections.ld
