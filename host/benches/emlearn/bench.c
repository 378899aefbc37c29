/* emlearn's C MLP forward pass on the golden Mlp<5,40,2> (tests/golden/mlp_5_40_2.ncan) and
 * the 64 inputs of the Rust forward bench (host/benches/inference.rs), for `cargo xtask bench`.
 *
 * net.h is generated from the model file by `cargo run -p neurocan-host --example
 * emlearn_net -- net.h`; build with `gcc -O3 -I<emlearn include dir> -I<dir of net.h>
 * bench.c -lm`. One forward is what `Mlp::forward_with` does: normalise the 5 inputs
 * (x * scale - offset * scale, emlearn has no normalisation of its own), emlearn's
 * `eml_net_regress` (5 -> 40 tanh -> 2 identity; its tanh is libm's `tanhf`), de-normalise
 * the 2 outputs. The outputs are checked against the Rust outputs (exact kernel) first.
 *
 * Prints `emlearn ns per forward: X` (the median of 9 rounds) and the largest difference. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "eml_net.h"
#include "net.h"

static float activations1[N_HIDDEN];
static float activations2[N_HIDDEN];
static const EmlNetLayer layers[2] = {
    {N_HIDDEN, N_INPUTS, layer0_weights, layer0_biases, EmlNetActivationTanh},
    {N_OUTPUTS, N_HIDDEN, layer1_weights, layer1_biases, EmlNetActivationIdentity},
};
static EmlNet net = {2, layers, activations1, activations2, N_HIDDEN};

static float input_shift[N_INPUTS];

static int forward(const float *x, float *y) {
    float xn[N_INPUTS];
    for (int i = 0; i < N_INPUTS; i++) {
        xn[i] = x[i] * input_scale[i] - input_shift[i];
    }
    if (eml_net_regress(&net, xn, N_INPUTS, y, N_OUTPUTS) != EmlOk) {
        return -1;
    }
    for (int o = 0; o < N_OUTPUTS; o++) {
        y[o] = y[o] * output_scale[o] + output_offset[o];
    }
    return 0;
}

static double now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    long iterations = argc > 1 ? atol(argv[1]) : 1000000;
    for (int i = 0; i < N_INPUTS; i++) {
        input_shift[i] = input_offset[i] * input_scale[i];
    }
    /* Same function as the Rust net: compare on every point. */
    double worst = 0.0, largest = 0.0;
    for (int k = 0; k < N_POINTS; k++) {
        float y[N_OUTPUTS];
        if (forward(&bench_inputs[k * N_INPUTS], y) != 0) {
            fprintf(stderr, "eml_net_regress failed at point %d\n", k);
            return 1;
        }
        for (int o = 0; o < N_OUTPUTS; o++) {
            double d = fabs((double)y[o] - (double)rust_outputs[k * N_OUTPUTS + o]);
            worst = d > worst ? d : worst;
            double m = fabs((double)rust_outputs[k * N_OUTPUTS + o]);
            largest = m > largest ? m : largest;
        }
    }
    if (worst > 1e-4 * (1.0 + largest)) {
        fprintf(stderr, "emlearn and Rust outputs differ by %g (largest output %g)\n", worst,
                largest);
        return 1;
    }
    enum { ROUNDS = 9 };
    double per[ROUNDS];
    volatile float sink = 0.0f;
    for (int r = 0; r < ROUNDS; r++) {
        float acc = 0.0f;
        double start = now_ns();
        for (long n = 0; n < iterations; n++) {
            float y[N_OUTPUTS];
            forward(&bench_inputs[(n & (N_POINTS - 1)) * N_INPUTS], y);
            acc += y[0] + y[1];
        }
        per[r] = (now_ns() - start) / (double)iterations;
        sink += acc;
    }
    qsort(per, ROUNDS, sizeof per[0], cmp);
    printf("emlearn ns per forward: %.1f (median of %d rounds of %ld; min %.1f, max %.1f)\n",
           per[ROUNDS / 2], ROUNDS, iterations, per[0], per[ROUNDS - 1]);
    printf("largest difference from the Rust outputs (exact kernel): %g (largest output %g)\n",
           worst, largest);
    return sink == 12345.0f; /* keeps the sums alive */
}
