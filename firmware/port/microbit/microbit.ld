/* microbit.ld - nRF51822 (micro:bit): 256 KB flash at 0, 16 KB RAM at 0x20000000. The last
 * word of RAM is the node-id strap (cm_sys.h). */
MEMORY
{
    FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 256K
    RAM (rwx)  : ORIGIN = 0x20000000, LENGTH = 16K
}
__cm_strap = 0x20003FFC;
INCLUDE cm_sections.ld
