# The CAN bus model (sim/bus): frame times, arbitration, queueing, the bench's planned load.
BUSMODEL_SRC := sim/bus/canbus_model.c

$(BIN)/test_canbus: tests/c/test_canbus.c $(BUSMODEL_SRC) sim/bus/canbus_model.h tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) -fsanitize=address -Isim/bus -Itests/c tests/c/test_canbus.c $(BUSMODEL_SRC) -lm -o $@
C_TESTS += $(BIN)/test_canbus
test-c: $(BIN)/test_canbus

# The SIL field bus (sim/bus/bus_net.c): delivery periods, delays, loss, queues, determinism.
$(BIN)/test_bus_net: tests/c/test_bus_net.c sim/bus/bus_net.c $(BUSMODEL_SRC) sim/bus/bus_net.h sim/bus/canbus_model.h tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) -fsanitize=address -Isim/bus -Itests/c tests/c/test_bus_net.c sim/bus/bus_net.c $(BUSMODEL_SRC) -lm -o $@
C_TESTS += $(BIN)/test_bus_net
test-c: $(BIN)/test_bus_net
