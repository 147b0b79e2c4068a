# mk/fuzz.mk - libFuzzer harnesses (tests/fuzz/, docs/testing.md "Fuzzing") and the observers'
# double-precision reference test (tests/c/test_observer_ref.c).
#
#   make fuzz                      build every harness into build/fuzz/ and run each for its
#                                  share of FUZZ_SECONDS (default 60 in all); non-zero exit on
#                                  any crash, leak, timeout or sanitizer report
#   make fuzz FUZZ_SECONDS=3600 FUZZ_HARNESSES="proto node"    a long campaign of some harnesses
#   make test-fuzz                 the short budget `make test` runs (FUZZ_TEST_SECONDS, 18 in all)
#
# Clang is required (libFuzzer ships with it; tools/setup-debian.sh installs clang and
# libclang-rt-dev). Without it the targets say so and fail.

FUZZ_CC           ?= clang
FUZZ_SECONDS      ?= 60
FUZZ_TEST_SECONDS ?= 18
FUZZ_DIR          := $(BUILD)/fuzz
FUZZ_OBJ          := $(FUZZ_DIR)/obj
# every harness: tests/fuzz/fuzz_<name>.c -> build/fuzz/fuzz_<name>
FUZZ_ALL          := $(patsubst tests/fuzz/fuzz_%.c,%,$(sort $(wildcard tests/fuzz/fuzz_*.c)))
FUZZ_HARNESSES    ?= $(FUZZ_ALL)
FUZZ_BINS         := $(patsubst %,$(FUZZ_DIR)/fuzz_%,$(FUZZ_ALL))
FUZZ_SAN          := -fsanitize=address,undefined -fno-sanitize-recover=all
FUZZ_CFLAGS        = $(WARN) -O2 -g $(FUZZ_SAN) $(INC) -Itests/fuzz
FUZZ_HDR          := tests/fuzz/fuzz_util.h $(ALL_HDR)

.PHONY: fuzz fuzz-build test-fuzz fuzz-check-cc test-observer-ref

fuzz-check-cc:
	@command -v $(FUZZ_CC) >/dev/null 2>&1 || { echo "fuzz: FAIL: $(FUZZ_CC) not found; the harnesses need clang with libFuzzer (Debian: clang libclang-rt-dev; \`make setup\` as root installs them)"; exit 1; }

fuzz-build: fuzz-check-cc $(FUZZ_BINS) ## build the libFuzzer harnesses into build/fuzz/ (clang, ASan + UBSan)

fuzz: fuzz-build ## run every libFuzzer harness for its share of FUZZ_SECONDS (default 60 in all); fails on any finding
	@bash tests/fuzz/run.sh $(FUZZ_DIR) $(FUZZ_SECONDS) $(FUZZ_HARNESSES)

# `make test` runs a short budget: time, not executions, so a slower machine just runs fewer.
test-fuzz: fuzz-build ## short fuzz run for `make test` (FUZZ_TEST_SECONDS, default 18 in all)
	@bash tests/fuzz/run.sh $(FUZZ_DIR) $(FUZZ_TEST_SECONDS) $(FUZZ_ALL)

test: test-fuzz

# The core under the fuzzer's instrumentation: both numeric builds, bundled like the host builds
# (only the table global, so both link into one program).
define fuzz_core_bundle
$(FUZZ_OBJ)/core_$(1).o: $(CORE_SRC) firmware/port/host/mehas_core_vt_impl.c $(CORE_HDR) firmware/port/host/mehas_core_vt.h | fuzz-check-cc
	@mkdir -p $(FUZZ_OBJ)/$(1)
	@for f in $(CORE_SRC) firmware/port/host/mehas_core_vt_impl.c; do \
	  $(FUZZ_CC) $(WARN) -O2 -g $(FUZZ_SAN) -fsanitize=fuzzer-no-link $(2) -DMEHAS_VT_NAME=mehas_core_$(1) $(INC) \
	    -c $$$$f -o $(FUZZ_OBJ)/$(1)/$$$$(basename $$$$f .c).o || exit 1; done
	@ld -r -o $$@.tmp $(FUZZ_OBJ)/$(1)/*.o
	@objcopy --keep-global-symbol=mehas_core_$(1) $$@.tmp $$@ && rm -f $$@.tmp
endef
$(eval $(call fuzz_core_bundle,float,))
$(eval $(call fuzz_core_bundle,fixed,-DMEHAS_NUMERIC_FIXED))
FUZZ_CORES := $(FUZZ_OBJ)/core_float.o $(FUZZ_OBJ)/core_fixed.o

# sources linked into each harness besides its own file
FUZZ_SRC_proto      := $(PROTO_SRC)
FUZZ_SRC_node       := $(APP_SRC) $(PROTO_SRC) $(HOST_SRC) $(FUZZ_CORES)
FUZZ_SRC_toml       := config/toml_lite.c
FUZZ_SRC_scenario   := $(SCN_SRC)
FUZZ_SRC_param_file := firmware/port/linux/mehas_param_file.c $(APP_SRC) $(PROTO_SRC) $(HOST_SRC) $(FUZZ_CORES)
FUZZ_SRC_bus_spec   := $(BUS_SRC)
FUZZ_SRC_udp_frame  := $(BUS_SRC)
FUZZ_SRC_text_frame := $(BUS_SRC) $(PROTO_SRC)
FUZZ_SRC_canframe_cli := $(PROTO_SRC)
FUZZ_SRC_slcan      := firmware/proto/mehas_slcan.c

$(FUZZ_DIR)/fuzz_%: tests/fuzz/fuzz_%.c $(FUZZ_HDR) $(SCN_SRC) $(PROTO_SRC) $(APP_SRC) $(BUS_SRC) \
                    firmware/port/linux/mehas_param_file.c tools/canframe/mehas_canpipe.c tools/canframe/mehas_canframe.c \
                    firmware/proto/mehas_slcan.c \
                    $(FUZZ_CORES) $(OBJ)/arm/arm2dof.o | fuzz-check-cc
	@mkdir -p $(FUZZ_DIR)
	$(FUZZ_CC) $(FUZZ_CFLAGS) -fsanitize=fuzzer $< $(FUZZ_SRC_$*) -lm -o $@

# ---- the observers against an independent double-precision reference, many steps under load ----
$(BIN)/test_observer_ref: tests/c/test_observer_ref.c $(HOST_SRC) $(PLANT_SRC) config/arm_params.c $(CORES_UBSAN) $(CORE_HDR) sim/plant/eha_plant.h tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) $(INC) tests/c/test_observer_ref.c $(HOST_SRC) $(PLANT_SRC) config/arm_params.c $(CORES_UBSAN) -lm -o $@

test-observer-ref: $(BIN)/test_observer_ref ## the observers (paper, local) vs a double-precision reference, thousands of steps under load
	@$(BIN)/test_observer_ref

test-c: test-observer-ref
