/*
 * metawalker on-board controller: see metawalker_controller.h.
 *
 * A line-for-line port of metawalker.robot.logic (logic_tick, stance_swing_state,
 * step_length), metawalker.learning.tilecoding (all_features) and
 * metawalker.learning.qlambda (q_all, argmax): the same operations in the same order, so
 * that given the same readings and weights it chooses what Python chooses, bit for bit.
 */
#if defined(__clang__)
#pragma STDC FP_CONTRACT OFF
#endif

#include "metawalker_controller.h"

#include <math.h>
#include <string.h>

#define MW_M1 UINT64_C(0xBF58476D1CE4E5B9)
#define MW_M2 UINT64_C(0x94D049BB133111EB)
#define MW_GOLDEN UINT64_C(0x9E3779B97F4A7C15)

/* ------------------------------------------------------------------ weights */
#if MW_WEIGHT_BITS == 16
static double mw_half_to_double(uint16_t h)
{
    int exponent = (h >> 10) & 0x1f;
    int mantissa = h & 0x3ff;
    double v;
    if (exponent == 0) {
        v = ldexp((double)mantissa, -24);
    } else if (exponent == 31) {
        v = mantissa ? NAN : INFINITY;
    } else {
        v = ldexp((double)(mantissa | 0x400), exponent - 25);
    }
    return (h & 0x8000) ? -v : v;
}
#endif

double mw_weight(uint32_t index)
{
#if MW_WEIGHT_BITS == 16
    return mw_half_to_double(mw_weights[index]);
#elif MW_WEIGHT_BITS == 32
    float f;
    uint32_t bits = mw_weights[index];
    memcpy(&f, &bits, sizeof f);
    return (double)f;
#else
    double d;
    uint64_t bits = mw_weights[index];
    memcpy(&d, &bits, sizeof d);
    return d;
#endif
}

double mw_action_torque(int action)
{
    return mw_actions[action];
}

/* ------------------------------------------------------------------ tile coding, greedy action */
static uint64_t mw_mix(uint64_t h)
{
    h = (h ^ (h >> 30)) * MW_M1;
    h = (h ^ (h >> 27)) * MW_M2;
    return h ^ (h >> 31);
}

int mw_greedy_action(const double state[MW_N_STATE], double *q)
{
    /* w[a][t]: the weight of action a in tiling t (one table read per distinct tile) */
    double w[MW_N_ACTIONS][MW_N_TILINGS];
    const uint64_t size = (uint64_t)MW_TABLE_SIZE;
    const double inv = 1.0 / MW_N_TILINGS;
    int t, i, a, best = 0;
    double q_best = 0.0;
    for (t = 0; t < MW_N_TILINGS; ++t) {
        uint64_t h = (uint64_t)(t + 1) * MW_GOLDEN;
        int64_t last = -1;
        double value = 0.0;
        for (i = 0; i < MW_N_STATE; ++i) {
            double u = (state[i] - mw_lows[i]) * mw_inv_widths[i];
            double top = (double)mw_tiles[i] - 1e-9;
            int64_t c;
            if (u < 0.0) {
                u = 0.0;
            } else if (u > top) {
                u = top;
            }
            c = (int64_t)floor(u + mw_offsets[t][i]);
            h = mw_mix(h ^ ((uint64_t)(c + 1) + MW_GOLDEN * (uint64_t)(i + 1)));
        }
        for (a = 0; a < MW_N_ACTIONS; ++a) {
            int64_t c = mw_action_coords[t][a];
            if (c != last) {
                value = mw_weight((uint32_t)(mw_mix(h ^ ((uint64_t)(c + 7) * MW_GOLDEN)) % size));
                last = c;
            }
            w[a][t] = value;
        }
    }
    for (a = 0; a < MW_N_ACTIONS; ++a) {
        double s = 0.0, qa;
        for (t = 0; t < MW_N_TILINGS; ++t) {
            s += w[a][t];
        }
        qa = s * inv;
        if (q != NULL) {
            q[a] = qa;
        }
        if (a == 0 || qa > q_best) {
            best = a;
            q_best = qa;
        }
    }
    return best;
}

/* ------------------------------------------------------------------ the robot's logic */
void mw_stance_swing_state(const mw_readings *r, int stance_right, double state[MW_N_STATE])
{
    double st_hip, st_rate, sw_hip, sw_rate, sw_knee, sw_knee_rate;
    if (!stance_right) {
        st_hip = r->hip_l_rad; st_rate = r->hip_rate_l_rps;
        sw_hip = r->hip_r_rad; sw_rate = r->hip_rate_r_rps;
        sw_knee = r->knee_r_rad; sw_knee_rate = r->knee_rate_r_rps;
    } else {
        st_hip = r->hip_r_rad; st_rate = r->hip_rate_r_rps;
        sw_hip = r->hip_l_rad; sw_rate = r->hip_rate_l_rps;
        sw_knee = r->knee_l_rad; sw_knee_rate = r->knee_rate_l_rps;
    }
    state[0] = r->body_rad + st_hip;
    state[1] = r->body_rate_rps + st_rate;
    state[2] = r->body_rad + sw_hip;
    state[3] = r->body_rate_rps + sw_rate;
    state[4] = state[2] + sw_knee;
    state[5] = state[3] + sw_knee_rate;
}

static double mw_ankle_behind_hip(double body, double hip, double knee)
{
    double thigh = body + hip;
    return MW_THIGH_M * sin(thigh) + MW_SHANK_M * sin(thigh + knee);
}

/* Forward distance of the swing ankle ahead of the stance ankle (m), from the joint angles. */
static double mw_step_length(const mw_readings *p, int swing)
{
    double behind_l = mw_ankle_behind_hip(p->body_rad, p->hip_l_rad, p->knee_l_rad);
    double behind_r = mw_ankle_behind_hip(p->body_rad, p->hip_r_rad, p->knee_r_rad);
    return swing == 1 ? behind_l - behind_r : behind_r - behind_l;
}

/* metawalker.robot.logic.logic_tick; returns 1 if a fall detector fired. */
static int mw_logic_tick(mw_controller *c, const mw_readings *r)
{
    double *ks = c->ks, *out = c->out;
    const double dt = MW_PHYSICS_DT_S;
    double power, dw, on_l, on_r, swing_on, swing_was_on;
    int stance, swing, latch;
    ks[MW_KS_SINCE_TOUCHDOWN] += dt;
    power = c->torque_nm * (r->hip_rate_l_rps - r->hip_rate_r_rps);
    dw = fabs(power) * dt;
    out[MW_OUT_WORK] += dw;
    ks[MW_KS_WORK] += dw;
    if (power > 0.0) {
        ks[MW_KS_POSITIVE_WORK] += power * dt;
    }
    if (r->fallen) {
        return 1;
    }
    on_l = r->foot_switch_l ? 1.0 : 0.0;
    on_r = r->foot_switch_r ? 1.0 : 0.0;
    stance = (int)ks[MW_KS_STANCE];
    swing = 1 - stance;
    swing_on = swing == 1 ? on_r : on_l;
    swing_was_on = swing == 1 ? ks[MW_KS_SWITCH_R] : ks[MW_KS_SWITCH_L];
    if (swing_on > 0.0 && swing_was_on == 0.0 && ks[MW_KS_SINCE_TOUCHDOWN] >= MW_MIN_STEP_INTERVAL_S) {
        /* A heel strike: the swing knee is straight and the foot lands ahead. */
        double swing_knee = swing == 1 ? r->knee_r_rad : r->knee_l_rad;
        if (swing_knee <= MW_KNEE_STRAIGHT_RAD) {
            double step = mw_step_length(&c->prev, swing);
            if (step >= MW_MIN_STEP_LENGTH_M) {
                ks[MW_KS_STANCE] = swing;
                c->latches[swing] = 1;
                ks[MW_KS_UNLATCH_TIMER] = 0.0;
                ks[MW_KS_FLEXED] = 0.0;
                ks[MW_KS_SINCE_TOUCHDOWN] = 0.0;
                ks[MW_KS_TOUCHDOWNS] += 1.0;
                out[MW_OUT_TOUCHDOWNS] += 1.0;
                if (fabs(r->hip_l_rad - r->hip_r_rad) <= MW_MAX_HIP_ANGLE_RAD) {
                    ks[MW_KS_FOOTSTEPS] += 1.0;
                    out[MW_OUT_FOOTSTEPS] += 1.0;
                    out[MW_OUT_STEP_LENGTH] += step;
                } else {
                    out[MW_OUT_STRETCHED] += 1.0;
                }
                stance = swing;
                swing = 1 - stance;
            }
        }
    }
    ks[MW_KS_SWITCH_L] = on_l;
    ks[MW_KS_SWITCH_R] = on_r;
    /* The swing knee: release after heel strike, re-latch once flexed and straight again. */
    latch = swing;
    if (ks[MW_KS_UNLATCH_TIMER] >= 0.0) {
        if (ks[MW_KS_UNLATCH_TIMER] >= MW_KNEE_RELEASE_DELAY_S) {
            c->latches[latch] = 0;
            ks[MW_KS_UNLATCH_TIMER] = -1.0;
        } else {
            ks[MW_KS_UNLATCH_TIMER] += dt;
        }
    } else if (c->latches[latch] == 0) {
        double knee = swing == 1 ? r->knee_r_rad : r->knee_l_rad;
        if (knee > MW_KNEE_FLEXED_RAD) {
            ks[MW_KS_FLEXED] = 1.0;
        } else if (ks[MW_KS_FLEXED] > 0.0 && knee <= MW_KNEE_STRAIGHT_RAD) {
            c->latches[latch] = 1;
        }
    }
    return 0;
}

/* ------------------------------------------------------------------ the controller */
static mw_command mw_command_now(const mw_controller *c)
{
    mw_command cmd;
    cmd.hip_torque_nm = c->torque_nm;
    cmd.knee_latch_l = c->latches[0];
    cmd.knee_latch_r = c->latches[1];
    return cmd;
}

static void mw_set_torque(mw_controller *c)
{
    double swing = mw_actions[c->action];
    double tau = c->ks[MW_KS_STANCE] != 0.0 ? -swing : swing;
    const double limit = MW_TORQUE_LIMIT_NM;
    c->torque_nm = tau > limit ? limit : (tau < -limit ? -limit : tau);
}

mw_command mw_start(mw_controller *c, const mw_readings *r, int stance_right)
{
    int stance = stance_right ? 1 : 0;
    memset(c, 0, sizeof *c);
    c->ks[MW_KS_STANCE] = stance;
    c->ks[stance == 0 ? MW_KS_SWITCH_L : MW_KS_SWITCH_R] = 1.0;
    c->ks[MW_KS_UNLATCH_TIMER] = -1.0;
    c->ks[MW_KS_SINCE_TOUCHDOWN] = 1.0;
    c->latches[0] = c->latches[1] = 1;
    c->prev = *r;
    mw_stance_swing_state(r, stance, c->state);
    c->action = mw_greedy_action(c->state, NULL);
    mw_set_torque(c);
    return mw_command_now(c);
}

mw_command mw_physics_tick(mw_controller *c, const mw_readings *r)
{
    if (c->stopped) {
        return mw_command_now(c);
    }
    if (mw_logic_tick(c, r)) {
        c->stopped = 1;
        c->torque_nm = 0.0;
    }
    c->prev = *r;
    c->ticks += 1;
    return mw_command_now(c);
}

mw_command mw_control_tick(mw_controller *c, const mw_readings *r)
{
    int i;
    if (c->stopped) {
        return mw_command_now(c);
    }
    mw_stance_swing_state(r, (int)c->ks[MW_KS_STANCE], c->state);
    c->action = mw_greedy_action(c->state, NULL);
    mw_set_torque(c);
    for (i = 0; i < MW_OUT_SIZE; ++i) {
        c->out[i] = 0.0;
    }
    c->ticks = 0;
    return mw_command_now(c);
}

mw_command mw_tick(mw_controller *c, const mw_readings *r)
{
    mw_command cmd = mw_physics_tick(c, r);
    if (!c->stopped && c->ticks == MW_TICKS_PER_CONTROL) {
        cmd = mw_control_tick(c, r);
    }
    return cmd;
}
