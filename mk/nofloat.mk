# mk/nofloat.mk - the fixed build cannot use float or double (firmware/core/include/mehas/mehas_nofloat.h).
#
#   make test-nofloat   the probe tests/c/probe_nofloat.c compiles without MEHAS_NUMERIC_FIXED
#                       and is rejected with it ("poisoned"), by the host compiler, by
#                       arm-none-eabi-gcc and by the M0+ objects' compiler (M0_CC) with the
#                       Cortex-M0+ flags of `make cross`

.PHONY: test-nofloat
test: test-nofloat
test-nofloat: ## the fixed build rejects float/double at compile time (probe, host and Cortex-M0+ compilers)
	@mkdir -p $(BUILD)/probe
	@set -e; n=0; for cc in "$(CC) $(WARN)" "$(ARM_CC) $(ARM_WARN) -mcpu=cortex-m0plus -mthumb" \
	    $(if $(filter-out $(ARM_CC),$(M0_CC)),"$(M0_CCX) $(ARM_WARN) -mcpu=cortex-m0plus -mthumb"); do \
	  $$cc -Ifirmware/core/include -c tests/c/probe_nofloat.c -o $(BUILD)/probe/float.o \
	    || { echo "test-nofloat: FAIL: the probe does not compile without MEHAS_NUMERIC_FIXED ($$cc)"; exit 1; }; \
	  if $$cc -DMEHAS_NUMERIC_FIXED -Ifirmware/core/include -c tests/c/probe_nofloat.c -o $(BUILD)/probe/fixed.o \
	      2>$(BUILD)/probe/fixed.err; then \
	    echo "test-nofloat: FAIL: double compiled in the fixed build ($$cc)"; exit 1; fi; \
	  { grep -q 'poisoned "double"' $(BUILD)/probe/fixed.err || { grep -q 'poisoned identifier' $(BUILD)/probe/fixed.err \
	      && grep -A1 'poisoned identifier' $(BUILD)/probe/fixed.err | grep -q 'double'; }; } \
	    || { echo "test-nofloat: FAIL: the fixed build failed, but not on the poisoned double:"; cat $(BUILD)/probe/fixed.err; exit 1; }; \
	  n=$$((n + 1)); \
	done; \
	echo "test-nofloat: $$n passed, 0 failed (double rejected in the fixed build by the host compiler and the Cortex-M0+ compilers)"
