/* cm_startup.c - Cortex-M reset and exception entry: the vector table, .data and .bss
 * initialisation, FPU enable (when the build uses the FPU), SysTick and the fault vectors.
 * The linker script (board folder, cm_sections.ld) places .isr_vector at the image base. */
#include <stdint.h>

#include "cm_board.h"
#include "cm_sys.h"

extern uint32_t _sidata, _sdata, _edata, _sbss, _ebss, _estack, _cm_stack_limit;
extern int main(void);

void cm_reset_handler(void);
void cm_nmi_handler(void);
void cm_hardfault_handler(void);
void cm_memmanage_handler(void);
void cm_busfault_handler(void);
void cm_usagefault_handler(void);
void cm_default_handler(void);
void cm_systick_handler(void);
void cm_irq_handler(void);

typedef void (*cm_vector_t)(void);

/* The table the core reads at reset: initial SP, then the exception entry points. IRQs are
 * not used (the UART is polled), so every one of them goes to the default handler. */
typedef struct {
    uint32_t *initial_sp;
    cm_vector_t vec[15 + 32];
} cm_vector_table_t;

__attribute__((section(".isr_vector"), used)) const cm_vector_table_t cm_vector_table = {
    &_estack,
    {
        cm_reset_handler, cm_nmi_handler, cm_hardfault_handler, cm_memmanage_handler, cm_busfault_handler,
        cm_usagefault_handler, 0, 0, 0, 0, cm_default_handler /* SVCall */, cm_default_handler /* DebugMon */, 0,
        cm_default_handler /* PendSV */, cm_systick_handler,
        /* IRQ 0..31: the board's UART wake-up, or an unexpected interrupt */
        cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler, cm_irq_handler,
    },
};

#define NVIC_ISER0 (*(volatile uint32_t *)0xE000E100u)
#define SCB_CPACR (*(volatile uint32_t *)0xE000ED88u)

void cm_reset_handler(void)
{
    uint32_t *src = &_sidata, *dst = &_sdata;
    while (dst < &_edata) *dst++ = *src++;
    for (dst = &_sbss; dst < &_ebss; dst++) *dst = 0u;
    /* paint the free stack (below the live frame) so a debugger can read the high-water mark */
    {
        uint32_t *sp;
        __asm__ volatile("mov %0, sp" : "=r"(sp));
        for (dst = &_cm_stack_limit; dst < sp - 16; dst++) *dst = CM_STACK_PAINT;
    }
#if defined(__ARM_FP)
    /* CP10 and CP11 full access before the first FPU instruction */
    SCB_CPACR |= (0xFu << 20);
    __asm__ volatile("dsb\n\tisb" ::: "memory");
#endif
    NVIC_ISER0 = 1u << cm_board_uart_irqn;
    (void)main();
    cm_fault_report("main returned");
}

void cm_nmi_handler(void) { cm_fault_report("NMI"); }
void cm_hardfault_handler(void) { cm_fault_report("HardFault"); }
void cm_memmanage_handler(void) { cm_fault_report("MemManage"); }
void cm_busfault_handler(void) { cm_fault_report("BusFault"); }
void cm_usagefault_handler(void) { cm_fault_report("UsageFault"); }
void cm_default_handler(void) { cm_fault_report("unexpected exception"); }

void cm_irq_handler(void)
{
    uint32_t ipsr;
    __asm__ volatile("mrs %0, ipsr" : "=r"(ipsr));
    if (ipsr == 16u + cm_board_uart_irqn) {
        cm_board_uart_wake_isr();
        return;
    }
    cm_fault_report("unexpected interrupt");
}
