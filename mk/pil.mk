# mk/pil.mk - bootable Cortex-M node images (firmware/port/<board>), the link allowlist of the
# M0+ image, and the processor-in-the-loop tests on QEMU (docs/targets.md).
#
#   build/arm/mps2-an386.elf        Cortex-M4F, float core     (QEMU machine mps2-an386)
#   build/arm/microbit.elf          Cortex-M0+ code, fixed core (QEMU machine microbit, a Cortex-M0)
#   build/arm/<board>-test.elf      the same with MEHAS_TEST_BUILD: semihosting exit, forced fault
#
# The objects are the ones a board links: the core, the protocol, the node application and its
# target loop, the common Cortex-M layer (firmware/port/cortexm) and the board file.

PIL_COMMON := firmware/port/cortexm/cm_startup.c firmware/port/cortexm/cm_time.c firmware/port/cortexm/cm_line.c \
              firmware/port/cortexm/cm_fault.c firmware/port/cortexm/cm_port.c firmware/port/cortexm/cm_nv.c \
              firmware/port/cortexm/cm_semihost.c firmware/port/cortexm/cm_main.c
PIL_FW_SRC := $(CORE_SRC) $(PROTO_SRC) firmware/proto/mehas_slcan.c $(APP_SRC) $(LOOP_SRC) firmware/port/host/mehas_core_vt_impl.c $(PIL_COMMON)
PIL_FW_HDR := $(ALL_HDR) firmware/port/port.h $(wildcard firmware/port/cortexm/*.h) $(wildcard firmware/port/cortexm/*.ld)
PIL_INC    := $(CROSS_INC) -Ifirmware/port/cortexm
# -ffp-contract=off: no fused multiply-add, so the M4F rounds like the host's float build
PIL_M4     := $(M4_FLAGS) -ffp-contract=off -DMEHAS_VT_NAME=mehas_core_float
PIL_M0     := $(M0_FLAGS) -DMEHAS_VT_NAME=mehas_core_fixed
PIL_LD     := -nostartfiles --specs=nano.specs -Wl,--gc-sections -Lfirmware/port/cortexm -Wl,-z,noexecstack

# $(1) image name, $(2) board folder, $(3) cpu flags, $(4) extra defines, $(5) compiler
define pil_image
$(BUILD)/arm/$(1).elf: $(PIL_FW_SRC) firmware/port/$(2)/board.c firmware/port/$(2)/$(2).ld $(PIL_FW_HDR) mk/pil.mk
	@mkdir -p $(BUILD)/arm/$(1)
	@rm -f $(BUILD)/arm/$(1)/*.o
	@for f in $(PIL_FW_SRC) firmware/port/$(2)/board.c; do \
	  $(5) $(ARM_WARN) $(3) $(4) $(PIL_INC) -c $$$$f -o $(BUILD)/arm/$(1)/$$$$(basename $$$$f .c).o || exit 1; done
	$(ARM_CC) $(3) $(PIL_LD) -T firmware/port/$(2)/$(2).ld -Wl,-Map,$(BUILD)/arm/$(1).map $(BUILD)/arm/$(1)/*.o -lgcc -o $$@
	@arm-none-eabi-size $$@ | tail -1 | awk '{printf "cross: %s text %d B, data %d B, bss %d B\n", "$$@", $$$$1, $$$$2, $$$$3}'
endef
$(eval $(call pil_image,mps2-an386,mps2-an386,$(PIL_M4),,$(ARM_CC)))
$(eval $(call pil_image,mps2-an386-test,mps2-an386,$(PIL_M4),-DMEHAS_TEST_BUILD,$(ARM_CC)))
$(eval $(call pil_image,microbit,microbit,$(PIL_M0),,$(M0_CCX)))
$(eval $(call pil_image,microbit-test,microbit,$(PIL_M0),-DMEHAS_TEST_BUILD,$(M0_CCX)))
$(BUILD)/arm/microbit.elf $(BUILD)/arm/microbit-test.elf: | m0-cc-check

PIL_IMAGES := $(BUILD)/arm/mps2-an386.elf $(BUILD)/arm/mps2-an386-test.elf $(BUILD)/arm/microbit.elf $(BUILD)/arm/microbit-test.elf
cross: $(PIL_IMAGES)

# The allowlist's self-check: the M0+ image plus a probe that uses float conversions and sinf
# must be rejected (tools/cross/probe_float.c), so the check is known to bite.
$(BUILD)/arm/probe-m0.map: $(BUILD)/arm/microbit.elf tools/cross/probe_float.c
	@$(M0_CCX) -std=c99 -Os $(M0_FLAGS) -ffunction-sections -c tools/cross/probe_float.c -o $(BUILD)/arm/probe_float.o
	@$(ARM_CC) $(M0_FLAGS) $(PIL_LD) -T firmware/port/microbit/microbit.ld -Wl,--undefined=mehas_probe_float \
	  -Wl,-Map,$@ $(BUILD)/arm/microbit/*.o $(BUILD)/arm/probe_float.o -lm -lgcc -o $(BUILD)/arm/probe-m0.elf

.PHONY: test-cross-allowlist
test-cross-allowlist: $(BUILD)/arm/microbit.elf $(BUILD)/arm/microbit-test.elf $(BUILD)/arm/probe-m0.map
	@tools/cross/link_allowlist.sh $(BUILD)/arm/microbit.map $(BUILD)/arm/microbit-test.map
	@if tools/cross/link_allowlist.sh $(BUILD)/arm/probe-m0.map > $(BUILD)/arm/probe-m0.verdict; then \
	  echo "test-cross: FAIL: the allowlist accepted the float probe"; exit 1; fi
	@echo "test-cross: the allowlist rejects the float probe: $$(sed 's/.*allowlist: //' $(BUILD)/arm/probe-m0.verdict)"
	@if arm-none-eabi-objdump -d $(BUILD)/arm/microbit.elf | grep -qE '\bv(add|mul|div|sqrt|mov|cvt)\.'; then \
	  echo "test-cross: FAIL: FPU instructions in the M0+ image"; exit 1; fi
test-cross: test-cross-allowlist

# The M0+ objects ship from M0_CC; the fixed core, the codec and the node must still compile
# warning-free with the other Cortex-M0+ compiler (arm-none-eabi-gcc and clang both stay usable).
M0_OTHER_CC = $(if $(findstring clang,$(notdir $(M0_CC))),$(ARM_CC),clang $(M0_CLANG_FLAGS))
.PHONY: test-cross-m0-other
test-cross-m0-other:
	@mkdir -p $(BUILD)/arm/m0-other
	@for f in $(CROSS_SRC); do $(M0_OTHER_CC) $(ARM_WARN) $(M0_FLAGS) -DMEHAS_VT_NAME=mehas_core_fixed $(CROSS_INC) \
	  -c $$f -o $(BUILD)/arm/m0-other/$$(basename $$f .c).o || { echo "test-cross: FAIL: $$f with $(M0_OTHER_CC)"; exit 1; }; done
	@echo "test-cross: the M0+ sources also compile warning-free with $(firstword $(M0_OTHER_CC))"
test-cross: test-cross-m0-other

# ---- the host side of PIL -----------------------------------------------------------------------
$(BIN)/mehas-slcan-link: tools/pil/mehas_slcan_link.c firmware/proto/mehas_slcan.c $(BUS_SRC) $(PROTO_SRC) $(ALL_HDR)
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(INC) tools/pil/mehas_slcan_link.c firmware/proto/mehas_slcan.c $(BUS_SRC) $(PROTO_SRC) -o $@
bins: $(BIN)/mehas-slcan-link

# ---- the PIL tests -----------------------------------------------------------------------------
.PHONY: test-pil
test-pil: cross bins venv ## PIL: the real images on QEMU (M4F float, M0 fixed) on the bench, equal to SIL; safety cases
	@PYTHONPATH=$(GEN)/py tools/netns-run.sh $(PY) -m pytest -q -rs -p no:cacheprovider tests/pil
test: test-pil

$(BIN)/test_slcan: tests/c/test_slcan.c firmware/proto/mehas_slcan.c firmware/proto/mehas_slcan.h tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) -fsanitize=address $(INC) tests/c/test_slcan.c firmware/proto/mehas_slcan.c -o $@
C_TESTS += $(BIN)/test_slcan
test-c: $(BIN)/test_slcan

# ---- flash over the GDB remote protocol (OpenOCD, pyOCD, J-Link, QEMU's gdb stub) ------------
# make flash BOARD=mps2-an386|microbit GDB=HOST:PORT [IMAGE=build/arm/<board>.elf]
.PHONY: flash
flash: ## load an image over a GDB server, verify, reset, run: make flash BOARD=microbit GDB=localhost:3333
	@test -n "$(BOARD)" -a -n "$(GDB)" || { echo "make flash: give BOARD=mps2-an386|microbit and GDB=HOST:PORT"; exit 2; }
	@test -f firmware/port/$(BOARD)/board.c || { echo "make flash: BOARD=$(BOARD): no such board (mps2-an386, microbit)"; exit 2; }
	@$(MAKE) -s $(or $(IMAGE),$(BUILD)/arm/$(BOARD).elf)
	@python3 tools/flash/mehas_flash.py --gdb $(GDB) $(or $(IMAGE),$(BUILD)/arm/$(BOARD).elf)

.PHONY: bench-pil
bench-pil: cross bins venv ## print measured PIL figures: image sizes, lockstep periods/s per QEMU target
	@PYTHONPATH=$(GEN)/py tools/netns-run.sh $(PY) tools/pil/pil_bench.py
