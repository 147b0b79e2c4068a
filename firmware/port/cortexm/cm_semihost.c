/* cm_semihost.c - ARM semihosting (bkpt 0xAB), compiled in test builds only: a product image
 * must never execute bkpt without a debugger (the core would lock up). QEMU needs
 * `-semihosting-config enable=on,target=native`. */
#include "cm_sys.h"

#if defined(MEHAS_TEST_BUILD)
static uint32_t semi_call(uint32_t op, const void *arg)
{
    register uint32_t r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xAB" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}

void cm_semi_puts(const char *s) { (void)semi_call(0x04u /* SYS_WRITE0 */, s); }

void cm_semi_exit(uint32_t code)
{
    uint32_t block[2];
    block[0] = 0x20026u; /* ADP_Stopped_ApplicationExit */
    block[1] = code;
    (void)semi_call(0x20u /* SYS_EXIT_EXTENDED */, block);
    for (;;) {
    }
}
#else
void cm_semi_puts(const char *s) { (void)s; }
void cm_semi_exit(uint32_t code)
{
    (void)code;
    for (;;) {
    }
}
#endif
