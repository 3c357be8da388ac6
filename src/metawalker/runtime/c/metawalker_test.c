/*
 * metawalker_test: the exported controller on recorded inputs, and its speed.
 *
 *   metawalker_test states FILE       one stance/swing state per line (6 numbers, rad and rad/s);
 *                                     prints the greedy action and its swing-leg torque (N m)
 *   metawalker_test ticks FILE [R]    one hardware reading per line (13 numbers: foot switch L, R,
 *                                     body, hip L, hip R, knee L, knee R, body rate, hip rate L, R,
 *                                     knee rate L, R, fallen); the first line starts the episode
 *                                     (R: standing on the right leg); prints after every line the
 *                                     motor torque, the knee latches L, R, the footsteps, the stance
 *   metawalker_test bench FILE [N]    times mw_greedy_action over the states of FILE, N rounds
 *   metawalker_test bench-ticks FILE [N]  times mw_tick over the readings of FILE, N rounds:
 *                                     microseconds per control step (its hardware ticks included)
 *   metawalker_test learn FILE [OUT]  (a learning export) one line per event: an op and 14 numbers
 *                                     (the 13 above and the hip's position, nan when unmeasured);
 *                                     op 0 / 1 starts an episode on the left / right leg, 2 is a
 *                                     tick, 3 ends the control step as a fault (MW_END_BLEW_UP),
 *                                     4 a tick whose control step ends with the floor
 *                                     (MW_END_FLOOR_ENDED); prints after every line the torque,
 *                                     latches, footsteps, stance, then 1 if a control step ended,
 *                                     its reward, the exploration rate, the action, 1 if it
 *                                     explored, the trace's length and the outcome; writes what
 *                                     was learned to OUT (`metawalker import OUT --out P.npz`)
 *   metawalker_test random N          (a learning export) the first N numbers of the exploration
 *                                     stream, one a line
 *   metawalker_test info              the policy's sizes
 *
 * Numbers are printed with 17 significant digits (exact for doubles).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "metawalker_controller.h"

static double *read_numbers(const char *path, int per_line, long *n_lines)
{
    FILE *f = fopen(path, "r");
    long cap = 1024, n = 0;
    double *v;
    if (f == NULL) {
        fprintf(stderr, "metawalker_test: cannot open %s\n", path);
        exit(2);
    }
    v = malloc(sizeof(double) * per_line * cap);
    for (;;) {
        int k, got = 0;
        if (n == cap) {
            cap *= 2;
            v = realloc(v, sizeof(double) * per_line * cap);
        }
        for (k = 0; k < per_line; ++k) {
            got += fscanf(f, "%lf", &v[n * per_line + k]);
        }
        if (got != per_line) {
            break;
        }
        ++n;
    }
    fclose(f);
    *n_lines = n;
    return v;
}

static mw_readings to_readings(const double *x)
{
    return mw_readings_from(x, 13);
}

#if MW_LEARNING
static int write_file(void *ctx, const void *data, size_t n)
{
    return fwrite(data, 1, n, (FILE *)ctx) == n ? 0 : 1;
}

/* The learning replay: see the usage above. */
static int learn(const char *path, const char *state_out)
{
    static mw_controller c;
    long n, i;
    double *x = read_numbers(path, 15, &n);
    mw_init(&c);
    for (i = 0; i < n; ++i) {
        const double *row = &x[i * 15];
        int op = (int)row[0], steps = c.control_steps, ended = c.outcome, control;
        mw_readings r = mw_readings_from(row + 1, 14);
        mw_command cmd;
        if (op == 0 || op == 1) {
            cmd = mw_start(&c, &r, op);
            steps = c.control_steps;
            ended = c.outcome;
        } else if (op == 3) {
            cmd = mw_control_tick_end(&c, &r, MW_END_BLEW_UP);
        } else {
            cmd = mw_physics_tick(&c, &r);
            if (!c.stopped && (op == 4 || c.ticks == MW_TICKS_PER_CONTROL)) {
                cmd = mw_control_tick_end(&c, &r, op == 4 ? MW_END_FLOOR_ENDED : MW_GOING);
            }
        }
        control = steps != c.control_steps || ended != c.outcome;
        printf("%.17g %d %d %d %d %d %.17g %.17g %d %d %d %d\n", cmd.hip_torque_nm, cmd.knee_latch_l,
               cmd.knee_latch_r, (int)c.ks[MW_KS_FOOTSTEPS], (int)c.ks[MW_KS_STANCE], control, c.reward, c.epsilon, c.action, c.explored,
               mw_trace_length(&c), c.outcome);
    }
    printf("learned %.17g %ld %ld %lu\n", c.learn.learning_time_s, c.learn.learning_runs, c.learn.discarded,
           (unsigned long)c.learn.draws);
    free(x);
    if (state_out != NULL) {
        FILE *f = fopen(state_out, "wb");
        if (f == NULL || mw_save_state(&c, write_file, f) != 0 || fclose(f) != 0) {
            fprintf(stderr, "metawalker_test: cannot write %s\n", state_out);
            return 1;
        }
    }
    return 0;
}
#endif

static void print_command(const mw_controller *c, mw_command cmd)
{
    printf("%.17g %d %d %d %d\n", cmd.hip_torque_nm, cmd.knee_latch_l, cmd.knee_latch_r,
           (int)c->ks[MW_KS_FOOTSTEPS], (int)c->ks[MW_KS_STANCE]);
}

int main(int argc, char **argv)
{
    long n, i, round, rounds;
    double *x;
    if (argc >= 2 && strcmp(argv[1], "info") == 0) {
        printf("tilings %d actions %d table %lu weight_bits %d weight_bytes %lu ticks_per_control %d\n",
               MW_N_TILINGS, MW_N_ACTIONS, (unsigned long)MW_TABLE_SIZE, MW_WEIGHT_BITS,
               (unsigned long)sizeof mw_weights, MW_TICKS_PER_CONTROL);
        return 0;
    }
    if (argc < 3) {
        fprintf(stderr, "usage: %s states|ticks|bench|bench-ticks|learn|info FILE [R|N|OUT]\n", argv[0]);
        return 2;
    }
    if (strcmp(argv[1], "learn") == 0 || strcmp(argv[1], "random") == 0) {
#if MW_LEARNING
        if (strcmp(argv[1], "random") == 0) {
            static mw_controller c;
            long k, count = atol(argv[2]);
            mw_init(&c);
            for (k = 0; k < count; ++k) {
                printf("%.17g\n", mw_random(&c.learn.rng));
            }
            return 0;
        }
        return learn(argv[2], argc > 3 ? argv[3] : NULL);
#else
        fprintf(stderr, "metawalker_test: learn and random need a learning export (metawalker export --learning)\n");
        return 2;
#endif
    }
    rounds = argc > 3 ? atol(argv[3]) : 20;
    if (strcmp(argv[1], "states") == 0 || strcmp(argv[1], "bench") == 0) {
        x = read_numbers(argv[2], MW_N_STATE, &n);
        if (strcmp(argv[1], "states") == 0) {
            for (i = 0; i < n; ++i) {
                int a = mw_greedy_action(&x[i * MW_N_STATE], NULL);
                printf("%d %.17g\n", a, mw_action_torque(a));
            }
        } else {
            long sum = 0;
            clock_t t0 = clock();
            for (round = 0; round < rounds; ++round) {
                for (i = 0; i < n; ++i) {
                    sum += mw_greedy_action(&x[i * MW_N_STATE], NULL);
                }
            }
            printf("greedy_action_us %.3f states %ld rounds %ld checksum %ld\n",
                   1e6 * (double)(clock() - t0) / CLOCKS_PER_SEC / ((double)n * rounds), n, rounds, sum);
        }
    } else if (strcmp(argv[1], "ticks") == 0 || strcmp(argv[1], "bench-ticks") == 0) {
        mw_controller c;
        int right = argc > 3 && strcmp(argv[3], "R") == 0;
        mw_readings start;
        x = read_numbers(argv[2], 13, &n);
        if (n < 1) {
            fprintf(stderr, "metawalker_test: no readings in %s\n", argv[2]);
            return 2;
        }
        start = to_readings(x);
        if (strcmp(argv[1], "ticks") == 0) {
            print_command(&c, mw_start(&c, &start, right));
            for (i = 1; i < n; ++i) {
                mw_readings r = to_readings(&x[i * 13]);
                print_command(&c, mw_tick(&c, &r));
            }
        } else {
            double torque_sum = 0.0;
            clock_t t0 = clock();
            for (round = 0; round < rounds; ++round) {
                mw_start(&c, &start, 0);
                for (i = 1; i < n; ++i) {
                    mw_readings r = to_readings(&x[i * 13]);
                    torque_sum += mw_tick(&c, &r).hip_torque_nm;
                }
            }
            printf("control_step_us %.3f physics_ticks %ld ticks_per_control %d rounds %ld checksum %.6g\n",
                   1e6 * (double)(clock() - t0) / CLOCKS_PER_SEC / ((double)(n - 1) * rounds / MW_TICKS_PER_CONTROL),
                   n - 1, MW_TICKS_PER_CONTROL, rounds, torque_sum);
        }
    } else {
        fprintf(stderr, "metawalker_test: unknown mode %s\n", argv[1]);
        return 2;
    }
    free(x);
    return 0;
}
