# mk/protocol.mk - the CAN protocol's one description (docs/protocol.md, "One source").
# firmware/proto/mehas_proto.toml is the authority; the DBC, the C layout header and the tables
# of docs/protocol.md are generated from it and checked in. `make` and `make test` check that
# they still agree with it (plain python3 >= 3.11, no venv needed); the C builds read the
# checked-in header and need no Python.
PROTO_TABLE := firmware/proto/mehas_proto.toml
PROTO_GEN   := firmware/proto/mehas.dbc firmware/proto/mehas_proto_layout.h docs/protocol.md

.PHONY: check-protocol gen-protocol
check-protocol: ## fail when the DBC, mehas_proto_layout.h or the tables of docs/protocol.md differ from mehas_proto.toml
	@python3 tools/gen_proto.py --check && echo "check-protocol: $(PROTO_GEN) agree with $(PROTO_TABLE)"

gen-protocol: ## regenerate the DBC, mehas_proto_layout.h and the tables of docs/protocol.md from mehas_proto.toml
	@python3 tools/gen_proto.py

all: check-protocol
test: check-protocol
