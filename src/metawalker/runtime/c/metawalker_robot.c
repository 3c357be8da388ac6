/*
 * metawalker_robot: the exported controller as the robot's own process, on a byte bus.
 *
 *   metawalker_robot [STATE_OUT]
 *
 * Reads fixed-size requests on standard input and answers each on standard output (pipes,
 * a socket or a serial line: the robot's bus), one request per hardware tick. This file is
 * the host side of the controller and uses POSIX (read, write, clock_gettime); the controller
 * itself (metawalker_controller.c) stays C99 without dependencies.
 *
 * Request, 120 bytes: uint32 op, uint32 sequence number, then 14 doubles: foot switch L, R,
 * body, hip L, hip R, knee L, knee R (rad), body rate, hip rates L, R, knee rates L, R
 * (rad/s), fallen, the hip's position (m; NaN when unmeasured). Native byte order.
 *   op 0 / 1   start an episode standing on the left / right leg (mw_start)
 *   op 2       one hardware tick (mw_tick)
 *   op 3       end the control step as a fault (mw_control_tick_end, MW_END_BLEW_UP)
 *   op 4       write what was learned to STATE_OUT (mw_save_state; learning exports)
 *   op 5       quit
 *   op 6       one hardware tick after which the floor ended (the link says so): at a control
 *              step, its end is MW_END_FLOOR_ENDED (mw_control_tick_end)
 * Reply, 72 bytes: uint32 sequence number, int32 knee latch L, R, int32 outcome (MW_END_*),
 * int32 1 when a control step ended, int32 footsteps, then doubles: the motor torque (N m),
 * the last control step's reward, the motor work since the start (J), the controller's own
 * compute for this request (ns of wall time), the time the reply was written (s,
 * CLOCK_MONOTONIC: the clock of Python's time.monotonic on Linux) and the compute's CPU time
 * (ns, CLOCK_THREAD_CPUTIME_ID: without the time the process was preempted).
 *
 * At start the process asks for the learned weight table in huge pages (madvise MADV_HUGEPAGE,
 * Linux, where transparent huge pages are enabled: on 4 KiB pages every read of the hashed
 * table is a page walk, which a virtual machine makes several memory reads long), then locks
 * its memory (mlockall, where permitted), so that no page fault (the weight table's first write,
 * for one) lands in a tick.
 *
 * Build: cc -std=c99 -O2 -ffp-contract=off metawalker_controller.c metawalker_policy.c
 *        metawalker_robot.c -lm -o metawalker_robot
 */
#define _POSIX_C_SOURCE 200809L
#define _DEFAULT_SOURCE /* madvise */

#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>
#include <unistd.h>

#include "metawalker_controller.h"

#define REQUEST_BYTES 120
#define REPLY_BYTES 72

/* Read (writing = 0) or write n bytes on the bus; 0 when all went through. */
static int transfer(unsigned char *buf, size_t n, int writing)
{
    size_t done = 0;
    while (done < n) {
        ssize_t k = writing ? write(1, buf + done, n - done) : read(0, buf + done, n - done);
        if (k <= 0) {
            return 1;
        }
        done += (size_t)k;
    }
    return 0;
}

static double clock_ns(clockid_t id)
{
    struct timespec t;
    clock_gettime(id, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

static double now_ns(void)
{
    return clock_ns(CLOCK_MONOTONIC);
}

#if MW_LEARNING
static int write_file(void *ctx, const void *data, size_t n)
{
    return fwrite(data, 1, n, (FILE *)ctx) == n ? 0 : 1;
}

/* Huge pages for the whole 2 MiB pages inside the table, before its first write (best effort). */
static void table_in_huge_pages(void)
{
#ifdef MADV_HUGEPAGE
    const uintptr_t huge = (uintptr_t)2 << 20;
    uintptr_t start = ((uintptr_t)mw_weights + huge - 1) & ~(huge - 1);
    uintptr_t end = ((uintptr_t)mw_weights + sizeof mw_weights) & ~(huge - 1);
    if (end > start) {
        (void)madvise((void *)start, (size_t)(end - start), MADV_HUGEPAGE);
    }
#endif
}
#endif

int main(int argc, char **argv)
{
    static mw_controller c;
    unsigned char req[REQUEST_BYTES], rep[REPLY_BYTES];
    const char *state_out = argc > 1 ? argv[1] : NULL;
    mw_command cmd;
    memset(&cmd, 0, sizeof cmd);
#if MW_LEARNING
    table_in_huge_pages();
    mw_init(&c);
#endif
    (void)mlockall(MCL_CURRENT | MCL_FUTURE); /* best effort: refused without the privilege */
    while (transfer(req, sizeof req, 0) == 0) {
        uint32_t op, seq;
        double x[14], t0, cpu0, compute, cpu, reward = 0.0, work, sent;
        int32_t ints[5];
        int was_stopped = c.stopped, k;
        mw_readings r;
        memcpy(&op, req, 4);
        memcpy(&seq, req + 4, 4);
        memcpy(x, req + 8, sizeof x);
        r = mw_readings_from(x, 14);
        if (op == 5) {
            break;
        }
        cpu0 = clock_ns(CLOCK_THREAD_CPUTIME_ID);
        t0 = now_ns();
        if (op == 0 || op == 1) {
            cmd = mw_start(&c, &r, (int)op);
            was_stopped = 1;
        } else if (op == 2) {
            cmd = mw_tick(&c, &r);
        } else if (op == 3) {
            cmd = mw_control_tick_end(&c, &r, MW_END_BLEW_UP);
        } else if (op == 6) {
            /* A tick after which the floor ended (the link says so): at a control step, that end. */
            cmd = mw_physics_tick(&c, &r);
            if (!c.stopped && c.ticks == MW_TICKS_PER_CONTROL) {
                cmd = mw_control_tick_end(&c, &r, MW_END_FLOOR_ENDED);
            }
        } else if (op == 4) {
#if MW_LEARNING
            FILE *f = state_out != NULL ? fopen(state_out, "wb") : NULL;
            if (f == NULL || mw_save_state(&c, write_file, f) != 0 || fclose(f) != 0) {
                fprintf(stderr, "metawalker_robot: cannot write the state to %s\n",
                        state_out != NULL ? state_out : "(no STATE_OUT given)");
                return 1;
            }
#else
            fprintf(stderr, "metawalker_robot: a greedy export has nothing to save\n");
            return 1;
#endif
        }
        compute = now_ns() - t0;
        cpu = clock_ns(CLOCK_THREAD_CPUTIME_ID) - cpu0;
#if MW_LEARNING
        reward = c.reward;
#endif
        /* A control step ended: the tick count was reset, or the episode ended. */
        ints[3] = !was_stopped && (op == 2 || op == 3 || op == 6) && (c.ticks == 0 || c.stopped);
        work = c.ks[MW_KS_WORK];
        ints[0] = cmd.knee_latch_l;
        ints[1] = cmd.knee_latch_r;
        ints[2] = c.outcome;
        ints[4] = (int32_t)c.ks[MW_KS_FOOTSTEPS];
        memset(rep, 0, sizeof rep);
        memcpy(rep, &seq, 4);
        for (k = 0; k < 5; ++k) {
            memcpy(rep + 4 + 4 * k, &ints[k], 4);
        }
        memcpy(rep + 24, &cmd.hip_torque_nm, 8);
        memcpy(rep + 32, &reward, 8);
        memcpy(rep + 40, &work, 8);
        memcpy(rep + 48, &compute, 8);
        sent = now_ns() * 1e-9;
        memcpy(rep + 56, &sent, 8);
        memcpy(rep + 64, &cpu, 8);
        if (transfer(rep, sizeof rep, 1) != 0) {
            return 1;
        }
    }
    (void)state_out;
    return 0;
}
