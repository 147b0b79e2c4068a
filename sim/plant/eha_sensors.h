/* eha_sensors.h - the bench's sensors between the plant and a node, shared by the emulator (HIL)
 * and the SIL runner, so both read the plant through the same model and the same noise sequence.
 * Scenario keys: [sensors] (docs/scenario.md). Host-side C99, double precision.
 *
 * Per channel (0 = position [m], 1 = velocity [m/s], 2 = force [N]): white Gaussian noise of the
 * given standard deviation, then a mid-tread quantizer of the given step (0 = none for either).
 * With force_from_pressures, channel 2 is not measured directly: two transducers read the chamber
 * pressures of a symmetric, critically centred valve, p1,2 = (ps + pr +- x3/Ap) / 2, each with its
 * own noise and quantization (pressure_noise_Pa, pressure_quantum_Pa), and x3 = Ap (p1 - p2).
 * Noise: xorshift64* + Box-Muller, one draw per noisy channel in the order x1, x2, (x3 | p1, p2),
 * deterministic for a given seed. */
#ifndef EHA_SENSORS_H
#define EHA_SENSORS_H

#include <stdint.h>

#include "eha_plant.h"

typedef struct {
    double quantum[3];
    double noise[3];
    int force_from_pressures;
    double pressure_quantum_Pa;
    double pressure_noise_Pa;
    double piston_area_m2;
    double pressure_sum_Pa;   /* ps + pr */
    uint64_t rng;
    int velocity_absent;      /* set after init: no velocity transducer, channel 1 reads 0 (the node
                               * estimates velocity from position, [sensors] velocity = "estimated") */
} eha_sensors_t;

void eha_sensors_init(eha_sensors_t *s, const double quantum[3], const double noise[3], unsigned long seed,
                      int force_from_pressures, double pressure_quantum_Pa, double pressure_noise_Pa,
                      const eha_plant_params_t *plant);

/* 1 when every measurement equals the plant's state (no noise, no quantization, x3 direct). */
int eha_sensors_ideal(const eha_sensors_t *s);

/* One sample of node state x: meas = what the transducers report (meas[1] = 0 with velocity_absent). */
void eha_sensors_measure(eha_sensors_t *s, const double x[3], double meas[3]);

#endif /* EHA_SENSORS_H */
