# mk/arm.mk - the 2-DOF arm load (sim/load, C++17 + Eigen 3) and its tests. docs/arm.md.
# The object is built without exceptions and RTTI, with fixed-size Eigen matrices only, so C
# programs link it with their usual C link line (no libstdc++); test-arm-link checks that.
CXX      ?= g++
EIGEN_INC := -isystem /usr/include/eigen3
CXXWARN  := -std=c++17 -Wall -Wextra -Werror -Wconversion -Wshadow -pedantic -fno-exceptions -fno-rtti
ARM_SRC  := sim/load/arm2dof.cpp
ARM_HDR  := sim/load/arm2dof.h config/arm_params.h

$(OBJ)/arm/arm2dof.o: $(ARM_SRC) $(ARM_HDR)
	@mkdir -p $(@D)
	$(CXX) $(CXXWARN) $(OPT) $(EIGEN_INC) -Isim/load -Iconfig -c $(ARM_SRC) -o $@

$(OBJ)/arm/arm2dof_ubsan.o: $(ARM_SRC) $(ARM_HDR)
	@mkdir -p $(@D)
	$(CXX) $(CXXWARN) $(OPT) $(SAN) $(EIGEN_INC) -Isim/load -Iconfig -c $(ARM_SRC) -o $@

# arm model invariants, the plant with the arm load, the scenario keys (arm2dof, theta_nominal), under UBSan
$(BIN)/test_arm: tests/c/test_arm.c sim/plant/eha_plant.c sim/plant/eha_sensors.c $(SCN_SRC) $(OBJ)/arm/arm2dof_ubsan.o sim/plant/eha_plant.h sim/plant/eha_sensors.h config/scenario.h $(ARM_HDR) tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) $(INC) tests/c/test_arm.c sim/plant/eha_plant.c sim/plant/eha_sensors.c $(SCN_SRC) $(OBJ)/arm/arm2dof_ubsan.o -lm -o $@

.PHONY: test-arm test-arm-link
test-arm: $(BIN)/test_arm test-arm-link ## the arm load's invariants (energy, statics, inertia matrix)
	$(BIN)/test_arm

# the arm object must reference nothing from the C++ runtime (C link lines stay as they are)
test-arm-link: $(OBJ)/arm/arm2dof.o
	@if nm -u $< | grep -E ' U (_Z|__cxa|__gxx|_Unwind)'; then \
	  echo "test-arm-link: FAIL: the arm object needs the C++ runtime"; exit 1; fi
	@echo "test-arm-link: 1 passed, 0 failed (arm2dof.o references only C symbols)"

test-c: test-arm

# ---- the velocity estimator: a self-contained firmware unit (integer only in every build) ------
VEL_SRC := firmware/core/src/mehas_vel_est.c
VEL_HDR := firmware/core/include/mehas/mehas_vel_est.h

$(BIN)/test_vel_est: tests/c/test_vel_est.c $(VEL_SRC) $(VEL_HDR) tests/c/mtest.h
	@mkdir -p $(BIN)
	$(CC) $(WARN) $(OPT) $(SAN) $(INC) tests/c/test_vel_est.c $(VEL_SRC) -lm -o $@

.PHONY: test-vel-est test-vel-cross
test-vel-est: $(BIN)/test_vel_est ## the velocity estimator against its error bounds
	$(BIN)/test_vel_est
test-c: test-vel-est

# cross-compiled for the M0+ (no FPU) and the M4F: no floating-point symbol, no FPU instruction
$(BUILD)/arm/vel/m0plus_vel_est.o: $(VEL_SRC) $(VEL_HDR)
	@mkdir -p $(@D)
	$(M0_CCX) $(ARM_WARN) $(M0_FLAGS) $(CROSS_INC) -c $(VEL_SRC) -o $@
$(BUILD)/arm/vel/m4f_vel_est.o: $(VEL_SRC) $(VEL_HDR)
	@mkdir -p $(@D)
	$(ARM_CC) $(ARM_WARN) $(M4_FLAGS) $(CROSS_INC) -c $(VEL_SRC) -o $@
test-vel-cross: $(BUILD)/arm/vel/m0plus_vel_est.o $(BUILD)/arm/vel/m4f_vel_est.o
	@for o in $^; do \
	  if $(ARM_NM) $$o | grep -E ' U (__aeabi_[fd]|__aeabi_[ui]2[fd]|__aeabi_[fd]2|__(add|sub|mul|div)[sd]f3|__float|__fix|__extend|__trunc|sqrtf?|fabs)'; then \
	    echo "test-vel-cross: FAIL: floating-point symbols in $$o"; exit 1; fi; \
	  if arm-none-eabi-objdump -d $$o | grep -qE '\bv[a-z]+\.f'; then echo "test-vel-cross: FAIL: FPU instructions in $$o"; exit 1; fi; \
	done
	@echo "test-vel-cross: 1 passed, 0 failed (velocity estimator: integer only on M0+ and M4F)"
test-cross: test-vel-cross
