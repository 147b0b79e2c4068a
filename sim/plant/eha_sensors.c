/* eha_sensors.c - the bench's sensors (see eha_sensors.h). */
#include "eha_sensors.h"

#include <math.h>

static double gauss(eha_sensors_t *s)
{
    /* xorshift64* + Box-Muller: deterministic for a given seed */
    double u1, u2;
    s->rng ^= s->rng >> 12;
    s->rng ^= s->rng << 25;
    s->rng ^= s->rng >> 27;
    u1 = ((double)((s->rng * 0x2545F4914F6CDD1Dull) >> 11) + 1.0) / 9007199254740993.0;
    s->rng ^= s->rng >> 12;
    s->rng ^= s->rng << 25;
    s->rng ^= s->rng >> 27;
    u2 = (double)((s->rng * 0x2545F4914F6CDD1Dull) >> 11) / 9007199254740992.0;
    return sqrt(-2.0 * log(u1)) * cos(6.283185307179586 * u2);
}

static double transducer(eha_sensors_t *s, double v, double noise, double quantum)
{
    if (noise > 0.0) v += noise * gauss(s);
    if (quantum > 0.0) v = quantum * floor(v / quantum + 0.5);
    return v;
}

void eha_sensors_init(eha_sensors_t *s, const double quantum[3], const double noise[3], unsigned long seed,
                      int force_from_pressures, double pressure_quantum_Pa, double pressure_noise_Pa,
                      const eha_plant_params_t *plant)
{
    int ch;
    for (ch = 0; ch < 3; ch++) {
        s->quantum[ch] = quantum[ch];
        s->noise[ch] = noise[ch];
    }
    s->force_from_pressures = force_from_pressures;
    s->pressure_quantum_Pa = pressure_quantum_Pa;
    s->pressure_noise_Pa = pressure_noise_Pa;
    s->piston_area_m2 = plant->piston_area_m2;
    s->pressure_sum_Pa = plant->supply_pressure_Pa + plant->return_pressure_Pa;
    s->rng = 0x9E3779B97F4A7C15ull ^ (uint64_t)seed;
    s->velocity_absent = 0;
}

int eha_sensors_ideal(const eha_sensors_t *s)
{
    int ch;
    if (s->force_from_pressures || s->velocity_absent) return 0;
    for (ch = 0; ch < 3; ch++) {
        if (s->quantum[ch] > 0.0 || s->noise[ch] > 0.0) return 0;
    }
    return 1;
}

void eha_sensors_measure(eha_sensors_t *s, const double x[3], double meas[3])
{
    meas[0] = transducer(s, x[0], s->noise[0], s->quantum[0]);
    meas[1] = transducer(s, x[1], s->noise[1], s->quantum[1]);
    if (s->velocity_absent) meas[1] = 0.0;
    if (!s->force_from_pressures) {
        meas[2] = transducer(s, x[2], s->noise[2], s->quantum[2]);
    } else {
        const double pl_Pa = x[2] / s->piston_area_m2;
        const double p1_Pa = transducer(s, 0.5 * (s->pressure_sum_Pa + pl_Pa), s->pressure_noise_Pa, s->pressure_quantum_Pa);
        const double p2_Pa = transducer(s, 0.5 * (s->pressure_sum_Pa - pl_Pa), s->pressure_noise_Pa, s->pressure_quantum_Pa);
        meas[2] = s->piston_area_m2 * (p1_Pa - p2_Pa);
    }
}
