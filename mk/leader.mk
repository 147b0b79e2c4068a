# mk/leader.mk - the leader's reference trajectory unit (firmware/core/src/mehas_traj.c): its C test,
# and a cross check that the unit carries no floating-point code in either core build.
TRAJ_SRC := firmware/core/src/mehas_traj.c
TRAJ_HDR := firmware/core/include/mehas/mehas_traj.h

$(BIN)/test_traj: tests/c/test_traj.c $(TRAJ_SRC) $(TRAJ_HDR) tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) $(INC) tests/c/test_traj.c $(TRAJ_SRC) -lm -o $@

.PHONY: test-traj test-traj-cross
test-traj: $(BIN)/test_traj ## the reference trajectory (sine, trapezoid) against its double-precision definition
	$(BIN)/test_traj
test-c: test-traj

$(BUILD)/arm/traj/m0plus_traj.o: $(TRAJ_SRC) $(TRAJ_HDR)
	@mkdir -p $(@D)
	$(M0_CCX) $(ARM_WARN) $(M0_FLAGS) $(CROSS_INC) -c $(TRAJ_SRC) -o $@
$(BUILD)/arm/traj/m4f_traj.o: $(TRAJ_SRC) $(TRAJ_HDR)
	@mkdir -p $(@D)
	$(ARM_CC) $(ARM_WARN) $(M4_FLAGS) $(CROSS_INC) -c $(TRAJ_SRC) -o $@
test-traj-cross: $(BUILD)/arm/traj/m0plus_traj.o $(BUILD)/arm/traj/m4f_traj.o ## no float code in the trajectory unit
	@for o in $^; do \
	  if $(ARM_NM) $$o | grep -E ' U (__aeabi_[fd]|__aeabi_[ui]2[fd]|__aeabi_[fd]2|__(add|sub|mul|div)[sd]f3|__float|__fix|__extend|__trunc|sqrtf?|fabs)'; then \
	    echo "test-traj-cross: FAIL: floating-point symbols in $$o"; exit 1; fi; \
	  if arm-none-eabi-objdump -d $$o | grep -qE '\bv[a-z]+\.f'; then echo "test-traj-cross: FAIL: FPU instructions in $$o"; exit 1; fi; \
	done
	@echo "test-traj-cross: 2 passed, 0 failed (no floating-point code in mehas_traj.o, M0+ and M4F)"
test-cross: test-traj-cross

# role 0 against a core with the role hooks compiled out (MEHAS_CTL_ROLES=0): bit for bit
$(eval $(call core_bundle,noroles,float_noroles,-DMEHAS_CTL_ROLES=0,))
$(eval $(call core_bundle,noroles,fixed_noroles,-DMEHAS_NUMERIC_FIXED -DMEHAS_CTL_ROLES=0,))
$(BIN)/test_roles_off: tests/c/test_roles_off.c $(CORES_REL) $(OBJ)/noroles/core_float_noroles.o $(OBJ)/noroles/core_fixed_noroles.o tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(INC) tests/c/test_roles_off.c $(HOST_SRC) $(CORES_REL) \
	  $(OBJ)/noroles/core_float_noroles.o $(OBJ)/noroles/core_fixed_noroles.o -lm -o $@
.PHONY: test-roles-off
test-roles-off: $(BIN)/test_roles_off ## role 0 steps bit for bit as the core without the leader/follower hooks
	$(BIN)/test_roles_off
test-c: test-roles-off
