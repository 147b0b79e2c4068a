# mk/layering.mk - the layering rules (tools/check_layering.sh, README.md "Layout"):
# firmware/ and config/ include nothing from sim/, target firmware nothing from config/, mehas-node links
# no code compiled from sim/. The check is known to bite: it must reject a probe that includes a
# sim/ header (tools/layering/probe_sim_include.c) and the SIL binary, which links the plant.
LAYER_INC := $(INC) -Ifirmware/port -Ifirmware/port/cortexm
LAYER_FW  := $(sort $(shell find firmware config -name '*.[ch]'))

.PHONY: test-layering
test-layering: $(BIN)/mehas-node $(BIN)/mehas-sil ## firmware/ includes nothing from sim/, mehas-node links no sim/ code (and the check rejects probes)
	@CC="$(CC)" INC="$(LAYER_INC)" tools/check_layering.sh includes $(LAYER_FW)
	@tools/check_layering.sh link $(BIN)/mehas-node
	@if CC="$(CC)" INC="$(LAYER_INC)" tools/check_layering.sh includes tools/layering/probe_sim_include.c >$(BUILD)/layering-probe.txt; then \
	  echo "test-layering: FAIL: the check accepted tools/layering/probe_sim_include.c"; exit 1; fi
	@if tools/check_layering.sh link $(BIN)/mehas-sil >>$(BUILD)/layering-probe.txt; then \
	  echo "test-layering: FAIL: the check accepted $(BIN)/mehas-sil, which links sim/"; exit 1; fi
	@echo "test-layering: passed (and it rejects the probes: $$(grep -c FAIL $(BUILD)/layering-probe.txt) violations found in them)"
test: test-layering
test-c: test-layering
