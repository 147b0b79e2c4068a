# mk/bench-target.mk - the controller step and the node-loop period counted instruction by
# instruction on the Cortex-M images (docs/targets-perf.md).
#
#   make bench-target        measure, print the table, write build/bench/target.json
#   make test-bench-target   fail when a step's or the period's instruction count grows > 10 % over the baseline
#
# The bench images are built from the shipped sources with the flags of `make cross`
# (ARM_WARN, M0_FLAGS with M0_CC, M4_FLAGS); only the blank port is replaced by the bench port
# (tools/bench/target/bench_port.c), which feeds a trajectory recorded from a SIL run.

BENCH_TGT      := $(BUILD)/bench
BENCH_TGT_SRC  := $(CORE_SRC) $(PROTO_SRC) $(APP_SRC) $(LOOP_SRC) firmware/port/host/mehas_core_vt_impl.c \
                  tools/bench/target/bench_port.c tools/bench/target/bench_prims.c
BENCH_TGT_ENTRY := -Wl,-u,bench_io -Wl,-u,bench_ctl_setup -Wl,-u,bench_ctl_feed -Wl,-u,bench_ctl_step \
                   -Wl,-u,bench_loop_setup -Wl,-u,bench_loop_prepare -Wl,-u,bench_loop_period \
                   -Wl,-u,bench_prims -Wl,-u,bench_prims_check
BENCH_TGT_ELFS := $(BENCH_TGT)/m0plus-fixed-bench.elf $(BENCH_TGT)/m4f-float-bench.elf

.PHONY: bench-target test-bench-target bench-target-images

$(BENCH_TGT)/m0plus-fixed-bench.elf: $(BENCH_TGT_SRC) $(ALL_HDR) firmware/port/port.h | m0-cc-check
	@mkdir -p $(BENCH_TGT)/m0plus
	@for f in $(BENCH_TGT_SRC); do $(M0_CCX) $(ARM_WARN) $(M0_FLAGS) -DMEHAS_VT_NAME=mehas_core_fixed $(CROSS_INC) -Ifirmware/core/src \
	  -c $$f -o $(BENCH_TGT)/m0plus/$$(basename $$f .c).o || exit 1; done
	$(ARM_CC) $(M0_FLAGS) --specs=nosys.specs -Wl,--gc-sections -Wl,-z,noexecstack $(BENCH_TGT_ENTRY) $(BENCH_TGT)/m0plus/*.o -o $@

$(BENCH_TGT)/m4f-float-bench.elf: $(BENCH_TGT_SRC) $(ALL_HDR) firmware/port/port.h
	@mkdir -p $(BENCH_TGT)/m4f
	@for f in $(BENCH_TGT_SRC); do $(ARM_CC) $(ARM_WARN) $(M4_FLAGS) -DMEHAS_VT_NAME=mehas_core_float $(CROSS_INC) -Ifirmware/core/src \
	  -c $$f -o $(BENCH_TGT)/m4f/$$(basename $$f .c).o || exit 1; done
	$(ARM_CC) $(M4_FLAGS) --specs=nosys.specs -Wl,--gc-sections $(BENCH_TGT_ENTRY) $(BENCH_TGT)/m4f/*.o -lm -o $@

# records one node's controller inputs and outputs in a real SIL run (both builds)
$(BIN)/mehas-target-trace: tools/bench/target_trace.c $(SIL_LIB) $(SCN_SRC) $(PLANT_SRC) $(HOST_SRC) $(CORES_REL) \
                           $(wildcard sim/*/*.h) $(CORE_HDR)
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(INC) tools/bench/target_trace.c $(SIL_LIB) $(SCN_SRC) $(PLANT_SRC) $(HOST_SRC) $(CORES_REL) -lm -o $@

bench-target-images: $(BENCH_TGT_ELFS) $(BIN)/mehas-target-trace

bench-target: bench-target-images venv ## count the step and node-loop instructions on Cortex-M0+ (fixed) and M4F (float); build/bench/target.json
	@$(PY) tools/bench/target_bench.py --out $(BENCH_TGT)/target.json

test: test-bench-target
test-bench-target: bench-target-images venv ## instruction counts of the step and the node-loop period within 10 % of tools/bench/target_baseline.json
	@$(PY) tools/bench/target_bench.py --out $(BENCH_TGT)/target-check.json --check tools/bench/target_baseline.json

# the codec's bit-field helpers against their bitwise definition (every start and length)
$(BIN)/test_proto_bits: tests/c/test_proto_bits.c $(PROTO_SRC) $(ALL_HDR) tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) -fsanitize=address $(INC) tests/c/test_proto_bits.c -o $@

.PHONY: test-proto-bits
test-c: test-proto-bits
test-proto-bits: $(BIN)/test_proto_bits ## the codec's bit-field helpers against their bitwise definition
	$(BIN)/test_proto_bits

# the step's cost-saving paths in both real builds (broadcast phase, c Kv e = -c s)
$(BIN)/test_ctl_perf: tests/c/test_ctl_perf.c $(HOST_SRC) $(CORES_UBSAN) $(ALL_HDR) tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) $(INC) tests/c/test_ctl_perf.c $(HOST_SRC) $(CORES_UBSAN) -lm -o $@

.PHONY: test-ctl-perf
test-c: test-ctl-perf
test-ctl-perf: $(BIN)/test_ctl_perf ## the step's cost-saving paths (broadcast phase, c Kv e = -c s), both builds
	$(BIN)/test_ctl_perf
