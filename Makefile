# mehas - the single entry point. `make help` lists the targets.
.DEFAULT_GOAL := all
SHELL := /bin/bash

BUILD   := build
BIN     := $(BUILD)/bin
OBJ     := $(BUILD)/obj
VENV    := .venv
PY      := $(VENV)/bin/python
CC      ?= cc
ARM_CC  := arm-none-eabi-gcc
ARM_NM  := arm-none-eabi-nm

# The core's discipline: C99, every warning an error. Host tools use the same flags.
WARN    := -std=c99 -Wall -Wextra -Werror -Wconversion -Wsign-conversion -Wshadow -pedantic
OPT     := -O2 -g
SAN     := -fsanitize=undefined -fno-sanitize-recover=all
# firmware/ never includes sim/ (tools/check_layering.sh); the node is compiled with FW_INC alone
FW_INC  := -Ifirmware/core/include -Ifirmware/port/host -Ifirmware/proto -Ifirmware/app -Ifirmware/port/linux -Iconfig
INC     := $(FW_INC) -Isim/plant -Isim/sil -Isim/bus -Isim/load -Itests/c

CORE_SRC := firmware/core/src/mehas_ctl.c firmware/core/src/mehas_gain.c firmware/core/src/mehas_params.c firmware/core/src/mehas_vel_est.c firmware/core/src/mehas_traj.c
CORE_HDR := $(wildcard firmware/core/include/mehas/*.h firmware/core/src/*.h)
PLANT_SRC := sim/plant/eha_plant.c sim/plant/eha_sensors.c $(OBJ)/arm/arm2dof.o # the arm load: C++/Eigen object, no C++ runtime (mk/arm.mk)
# config/: scenario files -> plant and node parameters (no sim/ code; the node links it)
SCN_SRC   := config/scenario.c config/toml_lite.c config/arm_params.c
NODEPAR_SRC := config/node_params.c
HOST_SRC  := firmware/port/host/mehas_core_select.c firmware/core/src/mehas_params.c
SIL_LIB   := sim/sil/sil_run.c $(NODEPAR_SRC) sim/sil/scenario_json.c sim/bus/canbus_model.c sim/bus/bus_net.c sim/bus/bus_scn.c firmware/proto/mehas_proto.c
EMU_BUSNET_SRC := sim/bus/canbus_model.c sim/bus/bus_net.c sim/bus/bus_scn.c # the emulator's relay: the SIL bus model
PROTO_SRC := firmware/proto/mehas_proto.c
APP_SRC   := firmware/app/mehas_node.c
LOOP_SRC  := firmware/app/mehas_node_loop.c
# the Linux bus layer: dispatch and spec parsing, one unit per transport, the host utilities
BUS_SRC   := firmware/port/linux/mehas_bus.c firmware/port/linux/mehas_bus_socketcan.c firmware/port/linux/mehas_bus_udp.c \
             firmware/port/linux/mehas_host.c
NODE_SRC  := firmware/port/linux/mehas_node_main.c firmware/port/linux/mehas_param_file.c
ALL_HDR   := $(wildcard firmware/*/*.h firmware/*/*/*.h firmware/core/include/mehas/*.h sim/*/*.h config/*.h)

# LCM: the pip package ships lcm-gen, liblcm and its headers; types are generated at build time.
GEN      := $(BUILD)/gen
PYSITE    = $(shell $(PY) -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
LCM_CFLAGS = -isystem $(PYSITE)/include -isystem $(GEN)/c
LCM_LIBS   = -L$(PYSITE)/lib -llcm -Wl,-rpath,$(PYSITE)/lib
LCM_TYPES := $(wildcard lcmtypes/*.lcm)
LCM_C     := $(patsubst lcmtypes/%.lcm,$(GEN)/c/mehas_%.c,$(LCM_TYPES))

.PHONY: all setup venv debs bins cross test test-c test-py test-cross test-vcan bench demo help clean

help: ## list the targets
	@grep -hE '^[a-zA-Z_-]+:.*## ' $(MAKEFILE_LIST) | sed -E 's/:.*## /\t/' | sort | expand -t 20

all: setup bins cross ## set up (venv, Debian packages), build everything into build/

# ---- setup ----------------------------------------------------------------------------------
setup: debs venv ## install what the build needs: Debian packages and the pinned .venv

debs:
	@bash tools/setup-debian.sh

venv: $(VENV)/.stamp $(VENV)/.stamp-sup
$(VENV)/.stamp: requirements.txt
	@test -x $(PY) || python3 -m venv $(VENV)
	@echo "setup: installing the pinned Python packages into $(VENV)"
	@$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt
	@touch $@
# the supervisor package and its `mehas` console command, editable (dependencies pinned above)
$(VENV)/.stamp-sup: supervisor/pyproject.toml $(VENV)/.stamp
	@$(PY) -m pip install -q --disable-pip-version-check --no-deps -e supervisor
	@touch $@

# ---- core bundles: each numeric build of the real core, with only its table global -----------
define core_bundle
$(OBJ)/$(1)/core_$(2).o: $(CORE_SRC) firmware/port/host/mehas_core_vt_impl.c $(CORE_HDR) firmware/port/host/mehas_core_vt.h
	@mkdir -p $(OBJ)/$(1)/$(2)
	@for f in $(CORE_SRC) firmware/port/host/mehas_core_vt_impl.c; do \
	  $(CC) $(WARN) $(OPT) $(3) $(4) -DMEHAS_VT_NAME=mehas_core_$(2) $(INC) -c $$$$f -o $(OBJ)/$(1)/$(2)/$$$$(basename $$$$f .c).o || exit 1; done
	@ld -r -o $$@.tmp $(OBJ)/$(1)/$(2)/*.o
	@objcopy --keep-global-symbol=mehas_core_$(2) $$@.tmp $$@ && rm -f $$@.tmp
endef
$(eval $(call core_bundle,rel,float,,))
$(eval $(call core_bundle,rel,fixed,-DMEHAS_NUMERIC_FIXED,))
$(eval $(call core_bundle,ubsan,float,,$(SAN)))
$(eval $(call core_bundle,ubsan,fixed,-DMEHAS_NUMERIC_FIXED,$(SAN)))

CORES_REL   := $(OBJ)/rel/core_float.o $(OBJ)/rel/core_fixed.o
CORES_UBSAN := $(OBJ)/ubsan/core_float.o $(OBJ)/ubsan/core_fixed.o

# ---- host programs ----------------------------------------------------------------------------
bins: $(BIN)/mehas-sil $(BIN)/mehas-bench $(BIN)/mehas-node $(BIN)/mehas-emu $(BIN)/mehas-canframe $(BIN)/mehas-canpipe lcm-py ## build the host programs

$(GEN)/.stamp-c: $(LCM_TYPES) $(VENV)/.stamp
	@mkdir -p $(GEN)/c
	$(VENV)/bin/lcm-gen -c --c-cpath $(GEN)/c --c-hpath $(GEN)/c $(LCM_TYPES)
	@touch $@
$(GEN)/.stamp-py: $(LCM_TYPES) $(VENV)/.stamp
	@mkdir -p $(GEN)/py
	$(VENV)/bin/lcm-gen -p --ppath $(GEN)/py $(LCM_TYPES)
	@touch $@
lcm-py: $(GEN)/.stamp-py

# generated code: compiled without the project's warning set (never edited, never committed)
$(OBJ)/lcm.a: $(GEN)/.stamp-c
	@mkdir -p $(OBJ)/lcm
	@for f in $(GEN)/c/*.c; do $(CC) -std=gnu99 -O2 -fPIC $(LCM_CFLAGS) -c $$f -o $(OBJ)/lcm/$$(basename $$f .c).o || exit 1; done
	@rm -f $@ && ar rcs $@ $(OBJ)/lcm/*.o

# the node: firmware/ and config/ only, no sim/ include path and no sim/ code (mk/layering.mk)
NODE_LINK := $(NODE_SRC) $(APP_SRC) $(BUS_SRC) $(PROTO_SRC) $(SCN_SRC) $(NODEPAR_SRC) $(HOST_SRC) $(CORES_REL)
$(BIN)/mehas-node: $(NODE_LINK) $(ALL_HDR)
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(FW_INC) $(NODE_LINK) -lm -o $@

$(BIN)/mehas-emu: sim/emulator/mehas_emu.c $(EMU_BUSNET_SRC) $(BUS_SRC) $(PROTO_SRC) $(SCN_SRC) $(PLANT_SRC) $(OBJ)/lcm.a $(ALL_HDR)
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(INC) $(LCM_CFLAGS) sim/emulator/mehas_emu.c $(EMU_BUSNET_SRC) $(BUS_SRC) $(PROTO_SRC) $(SCN_SRC) $(PLANT_SRC) $(OBJ)/lcm.a $(LCM_LIBS) -lm -o $@

$(BIN)/mehas-canframe: tools/canframe/mehas_canframe.c $(PROTO_SRC) $(ALL_HDR)
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(INC) tools/canframe/mehas_canframe.c $(PROTO_SRC) -o $@

$(BIN)/mehas-canpipe: tools/canframe/mehas_canpipe.c $(BUS_SRC) $(ALL_HDR)
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(INC) tools/canframe/mehas_canpipe.c $(BUS_SRC) -o $@

$(BIN)/mehas-sil: sim/sil/mehas_sil.c $(SIL_LIB) $(SCN_SRC) $(PLANT_SRC) $(HOST_SRC) $(CORES_REL) $(ALL_HDR)
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(INC) sim/sil/mehas_sil.c $(SIL_LIB) $(SCN_SRC) $(PLANT_SRC) $(HOST_SRC) $(CORES_REL) -lm -o $@

$(BIN)/mehas-bench: tools/bench/mehas_bench.c $(SIL_LIB) $(SCN_SRC) $(PLANT_SRC) $(HOST_SRC) $(CORES_REL) $(ALL_HDR)
	@mkdir -p $(BIN)
	$(CC) $(WARN) -O2 $(INC) tools/bench/mehas_bench.c $(SIL_LIB) $(SCN_SRC) $(PLANT_SRC) $(HOST_SRC) $(CORES_REL) -lm -o $@

# ---- cross build: Cortex-M0+ fixed (no FPU, no float code allowed), Cortex-M4F float ----------
ARM_WARN := -std=c99 -Wall -Wextra -Werror -Wconversion -Wsign-conversion -Wshadow -pedantic -Os -ffunction-sections -fdata-sections
M0_FLAGS := -mcpu=cortex-m0plus -mthumb -DMEHAS_NUMERIC_FIXED
# The Cortex-M0+ objects are compiled by M0_CC and linked by arm-none-eabi-gcc (newlib-nano,
# libgcc). The default is clang (target thumbv6m-none-eabi, newlib's headers, the short enums of
# the arm-none-eabi ABI, r7 free for the code): for the fixed step its Thumb-1 code takes about
# 12 % fewer estimated cycles than GCC 12's (docs/targets-perf.md, round 8). `make cross
# M0_CC=arm-none-eabi-gcc` builds them with GCC; the sources compile warning-free with both
# (test-cross).
M0_CC ?= clang
ARM_SYSROOT = $(realpath $(dir $(shell $(ARM_CC) -print-file-name=libc.a))..)
M0_CLANG_FLAGS = --target=thumbv6m-none-eabi --sysroot=$(ARM_SYSROOT) -fshort-enums -fomit-frame-pointer
M0_CCX = $(M0_CC) $(if $(findstring clang,$(notdir $(M0_CC))),$(M0_CLANG_FLAGS))
# an M0+ object's first prerequisite (order-only): the compiler is there, or the build says how
.PHONY: m0-cc-check
m0-cc-check:
	@command -v $(firstword $(M0_CC)) >/dev/null 2>&1 || { echo "cross: FAIL: M0_CC=$(M0_CC) not found: install it" \
	  "(Debian: clang; \`make setup\` as root installs it) or build the M0+ objects with GCC: make cross M0_CC=$(ARM_CC)"; exit 1; }
M4_FLAGS := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard -fno-math-errno -Wdouble-promotion
CROSS_SRC := $(CORE_SRC) $(PROTO_SRC) $(APP_SRC) $(LOOP_SRC) firmware/port/host/mehas_core_vt_impl.c firmware/port/blank/mehas_port_blank.c
CROSS_INC := -Ifirmware/core/include -Ifirmware/port -Ifirmware/port/host -Ifirmware/proto -Ifirmware/app

cross: $(BUILD)/arm/m0plus-fixed.elf $(BUILD)/arm/m4f-float.elf ## cross-build: the blank-port links (M0+ fixed, M4F float) and the bootable board images (docs/targets.md)

$(BUILD)/arm/m0plus-fixed.elf: $(CROSS_SRC) $(ALL_HDR) firmware/port/port.h | m0-cc-check
	@mkdir -p $(BUILD)/arm/m0plus
	@for f in $(CROSS_SRC); do $(M0_CCX) $(ARM_WARN) $(M0_FLAGS) -DMEHAS_VT_NAME=mehas_core_fixed $(CROSS_INC) -c $$f -o $(BUILD)/arm/m0plus/$$(basename $$f .c).o || exit 1; done
	$(ARM_CC) $(M0_FLAGS) --specs=nosys.specs -Wl,--gc-sections -Wl,-z,noexecstack $(BUILD)/arm/m0plus/*.o -o $@
	@arm-none-eabi-size $@ | tail -1 | awk '{printf "cross: %s text %d B, data %d B, bss %d B\n", "$@", $$1, $$2, $$3}'

$(BUILD)/arm/m4f-float.elf: $(CROSS_SRC) $(ALL_HDR) firmware/port/port.h
	@mkdir -p $(BUILD)/arm/m4f
	@for f in $(CROSS_SRC); do $(ARM_CC) $(ARM_WARN) $(M4_FLAGS) -DMEHAS_VT_NAME=mehas_core_float $(CROSS_INC) -c $$f -o $(BUILD)/arm/m4f/$$(basename $$f .c).o || exit 1; done
	$(ARM_CC) $(M4_FLAGS) --specs=nosys.specs -Wl,--gc-sections $(BUILD)/arm/m4f/*.o -lm -o $@
	@arm-none-eabi-size $@ | tail -1 | awk '{printf "cross: %s text %d B, data %d B, bss %d B\n", "$@", $$1, $$2, $$3}'

# ---- tests ----------------------------------------------------------------------------------
C_TESTS := $(BIN)/test_plant $(BIN)/test_scenario $(BIN)/test_core $(BIN)/test_fixed_prims $(BIN)/test_proto $(BIN)/test_node \
           $(BIN)/test_node_loop
C_TESTS_NETNS := $(BIN)/test_bus_udp

$(BIN)/test_proto: tests/c/test_proto.c $(PROTO_SRC) $(ALL_HDR) tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) -fsanitize=address $(INC) tests/c/test_proto.c $(PROTO_SRC) -o $@

$(BIN)/test_node: tests/c/test_node.c $(APP_SRC) $(PROTO_SRC) $(HOST_SRC) $(CORES_UBSAN) $(ALL_HDR) tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) $(INC) tests/c/test_node.c $(APP_SRC) $(PROTO_SRC) $(HOST_SRC) $(CORES_UBSAN) -lm -o $@

# the target main loop (port.h) on a fake port, against SIL
$(BIN)/test_node_loop: tests/c/test_node_loop.c $(APP_SRC) $(LOOP_SRC) $(SIL_LIB) $(SCN_SRC) $(PLANT_SRC) $(HOST_SRC) $(CORES_UBSAN) $(ALL_HDR) tests/c/mtest.h firmware/port/port.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) $(INC) -Ifirmware/port tests/c/test_node_loop.c $(APP_SRC) $(LOOP_SRC) $(SIL_LIB) $(SCN_SRC) $(PLANT_SRC) $(HOST_SRC) $(CORES_UBSAN) -lm -o $@

$(BIN)/test_bus_udp: tests/c/test_bus_udp.c $(BUS_SRC) $(ALL_HDR) tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) -fsanitize=address $(INC) tests/c/test_bus_udp.c $(BUS_SRC) -o $@

$(BIN)/test_plant: tests/c/test_plant.c $(PLANT_SRC) config/arm_params.c sim/plant/eha_plant.h tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) -fsanitize=address $(INC) tests/c/test_plant.c $(PLANT_SRC) config/arm_params.c -lm -o $@

$(BIN)/test_scenario: tests/c/test_scenario.c $(SCN_SRC) $(wildcard config/*.h) tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) -fsanitize=address $(INC) tests/c/test_scenario.c $(SCN_SRC) -lm -o $@

# fixed vs float, parameter path, API behaviour: both real builds, under UBSan
$(BIN)/test_core: tests/c/test_core.c $(HOST_SRC) $(CORES_UBSAN) tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) $(INC) tests/c/test_core.c $(HOST_SRC) $(CORES_UBSAN) -lm -o $@

# the fixed-point primitives against exact references, under UBSan
$(BIN)/test_fixed_prims: tests/c/test_fixed_prims.c firmware/core/src/mehas_gain.c $(CORE_HDR) tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) -DMEHAS_NUMERIC_FIXED $(INC) -Ifirmware/core/src tests/c/test_fixed_prims.c firmware/core/src/mehas_gain.c -lm -o $@

test: all test-cross test-c test-py test-vcan ## run every test; the last line says whether the VM suite ran
	@echo "make test: every suite passed; $$(cat $(BUILD)/vm/status 2>/dev/null || echo 'vcan suite: no status')"

test-c: $(C_TESTS) $(C_TESTS_NETNS) ## C unit tests (UBSan/ASan)
	@set -e; for t in $(C_TESTS); do $$t; done
	@set -e; for t in $(C_TESTS_NETNS); do tools/netns-run.sh $$t; done

# The fixed build must carry no floating-point code: the linked M0+ image may take only the
# integer run-time helpers, memcpy and memset from the libraries (an allowlist, mk/pil.mk).
test-cross: cross ## check the linked M0+ fixed image against the library allowlist (no float code)
	@echo "test-cross: passed (the M0+ image links only allowlisted library code)"

# pytest runs inside a private network namespace: UDP and LCM multicast never leave it.
test-py: bins venv ## Python tests (oracle, SIL, protocol, HIL over the user-space bus)
	@PYTHONPATH=$(GEN)/py tools/netns-run.sh $(PY) -m pytest -q tests/py

# SocketCAN needs a kernel that has it: the bench runs in a micro-VM (tools/vm). A VM that cannot
# start makes the tests SKIP, with the reason printed (-rs); they never pass without running.
test-vcan: bins venv ## HIL over SocketCAN vcan, inside a micro-VM (only what needs kernel SocketCAN)
	@rm -f $(BUILD)/vm/status
	@bash tools/vm/setup-vm.sh >/dev/null || echo "test-vcan: VM setup failed; the vcan tests will report SKIP"
	@PYTHONPATH=$(GEN)/py $(PY) -m pytest -q -rs -p no:cacheprovider tests/vcan

bench: bins venv ## print measured figures (not a test): core step, SIL, HIL on each bus, bus load
	@$(BIN)/mehas-bench
	@echo
	@tools/netns-run.sh $(PY) tools/bench/hil_bench.py --bus udp --nodes 2 8
	@echo
	@tools/vm/vm-run.sh build/vm/bench -- python3 tools/bench/hil_bench.py --bus socketcan:vcan0 --nodes 2 8 \
	  | grep -v '^vm-run: guest' || echo "bench: vcan figures not measured (micro-VM unavailable, see above)"

demo: all ## the paper's Section 4 and Section 5 experiments end to end on the default bus; results in out/demo
	@bash tools/demo.sh
	@bash tools/demo_sec5.sh

clean: ## remove build products
	rm -rf $(BUILD)

# ---- feature makefiles: one per area (fuzzing, target images, target bench, ...) ---------------
# Each mk/*.mk adds its own targets and, where it belongs in `make test`, a prerequisite of
# `test` (e.g. `test: test-fuzz-short`). `make help` lists their `## ` targets too.
-include $(sort $(wildcard mk/*.mk))
