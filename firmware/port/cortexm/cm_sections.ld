/* cm_sections.ld - the sections of a mehas Cortex-M image; the board script defines the
 * FLASH and RAM regions and __cm_strap, then INCLUDEs this. */
ENTRY(cm_reset_handler)

_estack = ORIGIN(RAM) + LENGTH(RAM) - 16;

SECTIONS
{
    .isr_vector ORIGIN(FLASH) : { KEEP(*(.isr_vector)) } > FLASH
    .text : { *(.text*) *(.rodata*) . = ALIGN(4); } > FLASH
    .ARM.exidx : { *(.ARM.exidx* .gnu.linkonce.armexidx.*) } > FLASH
    _sidata = LOADADDR(.data);
    .data : { . = ALIGN(4); _sdata = .; *(.data*) . = ALIGN(4); _edata = .; } > RAM AT > FLASH
    .bss (NOLOAD) : { . = ALIGN(4); _sbss = .; *(.bss*) *(COMMON) . = ALIGN(4); _ebss = .; } > RAM
    .noinit (NOLOAD) : { . = ALIGN(4); *(.noinit*) . = ALIGN(4); } > RAM
    _cm_stack_limit = .;
    /* the PIL run's measured high-water is about 3 KB (docs/targets.md): 4 KB leaves a margin */
    ASSERT(_estack - _cm_stack_limit >= 4096, "mehas: less than 4 KB of RAM left for the stack")
    /DISCARD/ : { *(.ARM.attributes) *(.comment) }
}
