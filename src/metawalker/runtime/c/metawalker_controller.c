/*
 * metawalker on-board controller: see metawalker_controller.h.
 *
 * A line-for-line port of metawalker.robot.logic (logic_tick, stance_swing_state,
 * step_length), metawalker.learning.tilecoding (all_features),
 * metawalker.learning.qlambda (q_all, q_one, argmax, choose, update, decay_trace, step),
 * metawalker.task.rewards (RewardScheme.reward) and metawalker.runtime.onboard
 * (OnboardController): the same operations in the same order, so that given the same
 * readings, weights and random stream it chooses and learns what Python does, bit for bit.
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
#if MW_WEIGHT_BITS == 16 && !MW_LEARNING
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
#if MW_LEARNING
    return (double)mw_weights[index];
#elif MW_WEIGHT_BITS == 16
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

/* The hash of the state's tile in tiling t (each input clipped to its range). */
static uint64_t mw_state_hash(const double state[MW_N_STATE], int t)
{
    uint64_t h = (uint64_t)(t + 1) * MW_GOLDEN;
    int i;
    for (i = 0; i < MW_N_STATE; ++i) {
        double u = (state[i] - mw_lows[i]) * mw_inv_widths[i];
        double top = (double)mw_tiles[i] - 1e-9;
        int64_t c;
        if (u < 0.0) {
            u = 0.0;
        } else if (u > top) {
            u = top;
        }
        /* u and the displacement are >= 0: the conversion's truncation is floor() */
        c = (int64_t)(u + mw_offsets[t][i]);
        h = mw_mix(h ^ ((uint64_t)(c + 1) + MW_GOLDEN * (uint64_t)(i + 1)));
    }
    return h;
}

/* The weight index of an action's tile coordinate c in a tiling of state hash h. */
static uint32_t mw_tile_index(uint64_t h, int64_t c)
{
    return (uint32_t)(mw_mix(h ^ ((uint64_t)(c + 7) * MW_GOLDEN)) % (uint64_t)MW_TABLE_SIZE);
}

/* The weight index of every run of equal action tile coordinates in every tiling
 * (tilecoding.all_features, which hashes once per run): action a's index in tiling t is
 * feats[mw_action_feature[a][t]]. */
static void mw_all_features(const double state[MW_N_STATE], uint32_t feats[MW_N_TILINGS * MW_MAX_RUNS])
{
    int t, j;
    for (t = 0; t < MW_N_TILINGS; ++t) {
        uint64_t h = mw_state_hash(state, t);
        for (j = 0; j < mw_n_runs[t]; ++j) {
            feats[t * MW_MAX_RUNS + j] = mw_tile_index(h, mw_run_coords[t][j]);
        }
    }
}

/* Q of every action from the weights w of the runs (qlambda.q_all: each action's sum over the
 * tilings in their order, then the mean). */
static void mw_q_from_runs(const double w[MW_N_TILINGS * MW_MAX_RUNS], double q[MW_N_ACTIONS])
{
    const double inv = 1.0 / MW_N_TILINGS;
    int t, a;
    for (a = 0; a < MW_N_ACTIONS; ++a) {
        const uint16_t *f = mw_action_feature[a];
        double s = 0.0;
        for (t = 0; t < MW_N_TILINGS; ++t) {
            s += w[f[t]];
        }
        q[a] = s * inv;
    }
}

int mw_greedy_action(const double state[MW_N_STATE], double *q)
{
    uint32_t feats[MW_N_TILINGS * MW_MAX_RUNS];
    double w[MW_N_TILINGS * MW_MAX_RUNS], qs[MW_N_ACTIONS];
    int t, j, a, best = 0;
    mw_all_features(state, feats);
    for (t = 0; t < MW_N_TILINGS; ++t) {
        for (j = 0; j < mw_n_runs[t]; ++j) {
            w[t * MW_MAX_RUNS + j] = mw_weight(feats[t * MW_MAX_RUNS + j]);
        }
    }
    mw_q_from_runs(w, qs);
    for (a = 1; a < MW_N_ACTIONS; ++a) {
        if (qs[a] > qs[best]) {
            best = a;
        }
    }
    if (q != NULL) {
        memcpy(q, qs, sizeof qs);
    }
    return best;
}

/* ------------------------------------------------------------------ the robot's logic */
mw_readings mw_readings_from(const double *x, int n)
{
    mw_readings r;
    r.foot_switch_l = x[0] != 0.0;
    r.foot_switch_r = x[1] != 0.0;
    r.body_rad = x[2];
    r.hip_l_rad = x[3];
    r.hip_r_rad = x[4];
    r.knee_l_rad = x[5];
    r.knee_r_rad = x[6];
    r.body_rate_rps = x[7];
    r.hip_rate_l_rps = x[8];
    r.hip_rate_r_rps = x[9];
    r.knee_rate_l_rps = x[10];
    r.knee_rate_r_rps = x[11];
    r.fallen = x[12] != 0.0;
    r.has_hip_x = n > 13 && x[13] == x[13];
    r.hip_x_m = r.has_hip_x ? x[13] : 0.0;
    return r;
}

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

#if MW_N_STATE > 6
static const int mw_extra_codes[MW_N_STATE - 6] = MW_EXTRA_CODES;

static double mw_ankle_below_hip(double body, double hip, double knee)
{
    double thigh = body + hip;
    return MW_THIGH_M * cos(thigh) + MW_SHANK_M * cos(thigh + knee);
}
#endif

/* The state the policy sees: the stance/swing state, then the extras the policy names
 * (metawalker.robot.logic.extra_state), from the readings and the logic's state. */
static void mw_state(mw_controller *c, const mw_readings *r)
{
    mw_stance_swing_state(r, (int)c->ks[MW_KS_STANCE], c->state);
#if MW_N_STATE > 6
    {
        const int stance = (int)c->ks[MW_KS_STANCE];
        int j;
        for (j = 0; j < MW_N_STATE - 6; ++j) {
            double value;
            if (mw_extra_codes[j] == MW_EXTRA_SWING_FOOT_HEIGHT) {
                double below_l = mw_ankle_below_hip(r->body_rad, r->hip_l_rad, r->knee_l_rad);
                double below_r = mw_ankle_below_hip(r->body_rad, r->hip_r_rad, r->knee_r_rad);
                value = stance == 0 ? below_l - below_r : below_r - below_l;
            } else if (mw_extra_codes[j] == MW_EXTRA_SWING_FOOT_REACH) {
                value = mw_step_length(r, 1 - stance);
            } else if (mw_extra_codes[j] == MW_EXTRA_SINCE_HEEL_STRIKE) {
                value = c->ks[MW_KS_SINCE_TOUCHDOWN];
            } else {
                value = c->ks[MW_KS_FOOTSTEPS];
            }
            c->state[6 + j] = value;
        }
    }
#endif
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

#if MW_RESIDUAL
/* Meta's PD on the last readings plus the action's offset, clipped, mirrored by the stance leg
 * (control.gains.PDGains.torque and OnboardController._set_torque, in the same order). */
static void mw_set_torque(mw_controller *c)
{
    const mw_readings *r = &c->prev;
    const int stance = (int)c->ks[MW_KS_STANCE];
    const double limit = MW_TORQUE_LIMIT_NM;
    double offset = mw_actions[c->action];
    double lead = stance == 0 ? r->hip_l_rad - r->hip_r_rad : r->hip_r_rad - r->hip_l_rad;
    double lead_rate = stance == 0 ? r->hip_rate_l_rps - r->hip_rate_r_rps : r->hip_rate_r_rps - r->hip_rate_l_rps;
    double tau = MW_PD_KP * (MW_PD_REFERENCE_RAD - lead) - MW_PD_KD * lead_rate;
    if (offset != 0.0) {
        tau += offset;
    }
    tau = tau > limit ? limit : (tau < -limit ? -limit : tau);
    c->torque_nm = stance == 1 ? -tau : tau;
}
#else
static void mw_set_torque(mw_controller *c)
{
    double swing = mw_actions[c->action];
    double tau = c->ks[MW_KS_STANCE] != 0.0 ? -swing : swing;
    const double limit = MW_TORQUE_LIMIT_NM;
    c->torque_nm = tau > limit ? limit : (tau < -limit ? -limit : tau);
}
#endif

static int mw_state_finite(const double state[MW_N_STATE])
{
    int i;
    for (i = 0; i < MW_N_STATE; ++i) {
        if (!(state[i] - state[i] == 0.0)) {
            return 0;
        }
    }
    return 1;
}

#if MW_LEARNING
/* ------------------------------------------------------------------ the random stream */
/* The low 64 bits of a * b and the high 64 bits, from 32-bit halves (C99 has no 128-bit type). */
static void mw_mul64(uint64_t a, uint64_t b, uint64_t *hi, uint64_t *lo)
{
    uint64_t a0 = a & 0xffffffffu, a1 = a >> 32, b0 = b & 0xffffffffu, b1 = b >> 32;
    uint64_t p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
    uint64_t mid = (p00 >> 32) + (p01 & 0xffffffffu) + (p10 & 0xffffffffu);
    *lo = (p00 & 0xffffffffu) | (mid << 32);
    *hi = p11 + (p01 >> 32) + (p10 >> 32) + (mid >> 32);
}

static uint64_t mw_pcg64_next(mw_pcg64 *g)
{
    /* state = state * multiplier + increment (mod 2^128), then the XSL-RR output. */
    const uint64_t mul_hi = UINT64_C(0x2360ED051FC65DA4), mul_lo = UINT64_C(0x4385DF649FCCF645);
    uint64_t hi, lo, x;
    unsigned rot;
    mw_mul64(g->state_lo, mul_lo, &hi, &lo);
    hi += g->state_hi * mul_lo + g->state_lo * mul_hi;
    g->state_lo = lo + g->inc_lo;
    g->state_hi = hi + g->inc_hi + (g->state_lo < lo ? 1u : 0u);
    x = g->state_hi ^ g->state_lo;
    rot = (unsigned)(g->state_hi >> 58);
    return (x >> rot) | (x << ((64u - rot) & 63u));
}

double mw_random(mw_pcg64 *g)
{
    return (double)(mw_pcg64_next(g) >> 11) * (1.0 / 9007199254740992.0);
}

double mw_epsilon_at(double learning_time_s)
{
    return MW_EPSILON * pow(MW_EPSILON_DECAY_PER_S, learning_time_s);
}

/* ------------------------------------------------------------------ Watkins' Q(lambda) */
/* The trace slot of a weight (qlambda's slot_of) in a small open-addressing map instead of an
 * array over the whole table: the map (a few KiB) stays in the cache, where a table-sized array
 * cost a cache miss for every traced weight at every control tick. */
static uint32_t mw_map_home(uint32_t f)
{
    return (uint32_t)((f * UINT32_C(2654435761)) & (uint32_t)(MW_SLOT_MAP_SIZE - 1));
}

static int32_t mw_slot_find(const mw_trace *tr, uint32_t f)
{
    uint32_t i = mw_map_home(f);
    while (tr->map_key[i] != 0) {
        if (tr->map_key[i] == f + 1) {
            return tr->map_slot[i];
        }
        i = (i + 1) & (uint32_t)(MW_SLOT_MAP_SIZE - 1);
    }
    return -1;
}

static void mw_slot_put(mw_trace *tr, uint32_t f, int32_t slot)
{
    uint32_t i = mw_map_home(f);
    while (tr->map_key[i] != 0 && tr->map_key[i] != f + 1) {
        i = (i + 1) & (uint32_t)(MW_SLOT_MAP_SIZE - 1);
    }
    tr->map_key[i] = f + 1;
    tr->map_slot[i] = slot;
}

static void mw_trace_empty(mw_trace *tr)
{
    memset(tr->map_key, 0, sizeof tr->map_key);
    tr->n = 0;
}

/* Up to `budget` of the last update's weight moves (qlambda.update's loop), each followed by
 * that entry's decay (qlambda.decay_trace) when the trace is kept: the same operations on every
 * weight as the two loops one after the other, each weight being traced once. */
static void mw_move(mw_learner *l, int budget)
{
    const double decay = MW_GAMMA * MW_LAMBDA;
    const mw_trace *src = &l->traces[1 - l->cur];
    mw_trace *dst = &l->traces[l->cur];
    int k = l->done, end;
    if (!l->pending) {
        return;
    }
    end = budget < src->n - k ? k + budget : src->n;
    for (; k < end; ++k) {
        uint32_t f = src->idx[k];
        mw_weights[f] += l->step * src->e[k];
        if (l->keep) {
            double e = src->e[k] * decay;
            if (e >= MW_TRACE_THRESHOLD) {
                dst->idx[dst->n] = f;
                dst->e[dst->n] = e;
                mw_slot_put(dst, f, dst->n);
                dst->n += 1;
            }
        }
    }
    l->done = k;
    if (k == src->n) {
        l->pending = 0;
    }
}

/* A weight as the last update leaves it, whether or not its move is made yet (exact: the move's
 * own arithmetic). */
static double mw_w(const mw_learner *l, uint32_t f)
{
    if (l->pending) {
        const mw_trace *src = &l->traces[1 - l->cur];
        int32_t slot = mw_slot_find(src, f);
        if (slot >= l->done) {
            return (double)(mw_weight_t)(mw_weights[f] + l->step * src->e[slot]);
        }
    }
    return (double)mw_weights[f];
}

/* Q of every action (qlambda.q_all); while moves are still to be made, one look into the moved
 * trace per run. */
static void mw_q_all(mw_controller *c)
{
    double w[MW_N_TILINGS * MW_MAX_RUNS];
    int t, j;
    for (t = 0; t < MW_N_TILINGS; ++t) {
        for (j = 0; j < mw_n_runs[t]; ++j) {
            uint32_t f = c->feats[t * MW_MAX_RUNS + j];
            w[t * MW_MAX_RUNS + j] = c->learn.pending ? mw_w(&c->learn, f) : (double)mw_weights[f];
        }
    }
    mw_q_from_runs(w, c->q);
}

static int mw_argmax(const double *q)
{
    int a, best = 0;
    for (a = 1; a < MW_N_ACTIONS; ++a) {
        if (q[a] > q[best]) {
            best = a;
        }
    }
    return best;
}

/* Epsilon-greedy around the greedy action best: two random numbers per choice, as qlambda.choose. */
static int mw_choose(mw_controller *c, double epsilon, int best)
{
    double u_explore = mw_random(&c->learn.rng), u_action = mw_random(&c->learn.rng);
    int a = best;
    c->learn.draws += 2;
    if (u_explore < epsilon) {
        a = (int)(u_action * MW_N_ACTIONS);
        if (a > MW_N_ACTIONS - 1) {
            a = MW_N_ACTIONS - 1;
        }
    }
    c->explored = c->q[a] < c->q[best] ? 1 : 0;
    c->epsilon = epsilon;
    return a;
}

/* Cut the trace (qlambda.clear_trace); moves still to be made are made, without the decay. */
static void mw_clear_trace(mw_learner *l)
{
    mw_trace_empty(&l->traces[l->cur]);
    l->keep = 0;
}

/* Replace the trace of (s, a), then move every traced weight by alpha * delta * e (over the
 * next hardware ticks) and decay the trace (keep = 1) or cut it (keep = 0). */
static void mw_update(mw_controller *c, double target, int keep)
{
    mw_learner *l = &c->learn;
    mw_trace *tr;
    double s = 0.0, delta;
    int t, n;
    mw_move(l, MW_TRACE_CAPACITY); /* the last update's moves, if a step ended early */
    tr = &l->traces[l->cur];
    n = tr->n;
    for (t = 0; t < MW_N_TILINGS; ++t) {
        s += (double)mw_weights[c->sa[t]];
    }
    delta = target - s / MW_N_TILINGS;
    for (t = 0; t < MW_N_TILINGS; ++t) {
        uint32_t f = c->sa[t];
        int32_t slot = mw_slot_find(tr, f);
        if (slot >= 0) {
            tr->e[slot] = 1.0;
        } else {
            tr->idx[n] = f;
            tr->e[n] = 1.0;
            mw_slot_put(tr, f, n);
            n += 1;
        }
    }
    tr->n = n;
    l->step = MW_ALPHA * delta;
    l->keep = keep;
    l->done = 0;
    l->pending = 1;
    l->cur = 1 - l->cur;
    mw_trace_empty(&l->traces[l->cur]);
}

void mw_settle(mw_controller *c)
{
    mw_move(&c->learn, MW_TRACE_CAPACITY);
}

int mw_trace_length(const mw_controller *c)
{
    const mw_learner *l = &c->learn;
    const double decay = MW_GAMMA * MW_LAMBDA;
    int n = l->traces[l->cur].n, k;
    if (l->pending && l->keep) {
        const mw_trace *src = &l->traces[1 - l->cur];
        for (k = l->done; k < src->n; ++k) {
            n += src->e[k] * decay >= MW_TRACE_THRESHOLD;
        }
    }
    return n;
}

/* qlambda.step: modes as its StepMode. */
enum { MW_CONTINUE = 0, MW_TERMINAL, MW_TRUNCATED, MW_BEGIN };

static void mw_learn_step(mw_controller *c, double reward, int mode, double epsilon)
{
    int a, t, best;
    if (mode == MW_TERMINAL) {
        mw_update(c, reward, 0);
        return;
    }
    mw_all_features(c->state, c->feats);
    mw_q_all(c);
    if (mode == MW_TRUNCATED) {
        mw_update(c, reward + MW_GAMMA * c->q[mw_argmax(c->q)], 0);
        return;
    }
    best = mw_argmax(c->q);
    a = mw_choose(c, epsilon, best);
    if (mode == MW_CONTINUE) {
        mw_update(c, reward + MW_GAMMA * c->q[best], !c->explored);
    }
    for (t = 0; t < MW_N_TILINGS; ++t) {
        c->sa[t] = c->feats[mw_action_feature[a][t]];
    }
    c->action = a;
}

void mw_init(mw_controller *c)
{
    mw_learner *l = &c->learn;
    memset(c, 0, sizeof *c); /* an empty trace and slot map */
    memcpy(mw_weights, mw_weights_initial, sizeof mw_weights);
    l->rng.state_hi = MW_RNG_STATE_HI;
    l->rng.state_lo = MW_RNG_STATE_LO;
    l->rng.inc_hi = MW_RNG_INC_HI;
    l->rng.inc_lo = MW_RNG_INC_LO;
    l->learning_time_s = MW_LEARNING_TIME_S;
    l->learning_runs = MW_LEARNING_RUNS;
    l->initialised = 1;
}

/* The hip's forward position (m): measured, else leg odometry (OnboardController.hip_x_m). */
static double mw_hip_x(const mw_controller *c, const mw_readings *r)
{
    int stance = (int)c->ks[MW_KS_STANCE];
    if (r->has_hip_x) {
        return r->hip_x_m;
    }
    return c->ankle_x + mw_ankle_behind_hip(r->body_rad, stance == 1 ? r->hip_r_rad : r->hip_l_rad,
                                            stance == 1 ? r->knee_r_rad : r->knee_l_rad);
}

/* The "decision" work of the step starting now: |swing torque| (clipped) x |thigh rates'
 * difference| x the control step (task.episode.Episode.step). */
static void mw_decision_work(mw_controller *c)
{
    double tau = fabs(mw_actions[c->action]);
    if (tau > MW_TORQUE_LIMIT_NM) {
        tau = MW_TORQUE_LIMIT_NM;
    }
    c->decision_work = tau * fabs(c->state[3] - c->state[1]) * MW_CONTROL_DT_S;
}

/* The trainer's reward of the control step (task.rewards.RewardScheme.reward). */
static double mw_reward(const mw_controller *c, double hip_dx)
{
    const double *out = c->out;
    double work, r;
#if MW_WORK_MEASURE == 1
    work = -c->pw0 + c->ks[MW_KS_POSITIVE_WORK];
#elif MW_WORK_MEASURE == 2
    work = c->decision_work;
#else
    work = out[MW_OUT_WORK];
#endif
    r = MW_PER_FOOTSTEP * out[MW_OUT_FOOTSTEPS] + MW_PER_METER * out[MW_OUT_STEP_LENGTH] + MW_PER_JOULE * work +
        MW_PER_SECOND * MW_CONTROL_DT_S;
    if (hip_dx < 0.0) {
        r += MW_BACKWARD_PER_SECOND * MW_CONTROL_DT_S;
    }
    return r;
}

/* Which of two ends wins: the smaller code (the rulebook's END_CODES follow OUTCOME_ORDER). */
static int mw_first_end(int a, int b)
{
    if (a == MW_GOING) {
        return b;
    }
    if (b == MW_GOING) {
        return a;
    }
    return a < b ? a : b;
}

/* OnboardController._end_control_step. */
static void mw_end_control_step(mw_controller *c, const mw_readings *r, int end)
{
    mw_learner *l = &c->learn;
    int outcome = end, i;
    c->control_steps += 1;
    c->reward = mw_reward(c, mw_hip_x(c, r) - c->x0);
    if (c->ks[MW_KS_FOOTSTEPS] >= MW_MAX_FOOTSTEPS) {
        outcome = mw_first_end(outcome, MW_END_FOOTSTEPS);
    } else if (c->control_steps >= MW_TIMEOUT_STEPS) {
        outcome = mw_first_end(outcome, MW_END_TIMED_OUT);
    }
    if (!(outcome != MW_GOING && outcome == MW_END_BLEW_UP)) {
        mw_state(c, r);
        if (!mw_state_finite(c->state)) {
            /* Garbage readings: end as a fault, without learning from them. */
            outcome = MW_END_BLEW_UP;
        }
    }
    if (outcome == MW_GOING) {
        double t = l->learning_time_s + (double)c->control_steps * MW_CONTROL_DT_S;
        mw_learn_step(c, c->reward, MW_CONTINUE, mw_epsilon_at(t));
    } else {
        if (outcome == MW_END_BLEW_UP) {
            mw_clear_trace(l);
            l->discarded += 1;
        } else {
            int terminal = outcome == MW_END_FELL || outcome == MW_END_FOOTSTEPS;
            mw_learn_step(c, c->reward, terminal ? MW_TERMINAL : MW_TRUNCATED, 0.0);
        }
        l->learning_time_s += (double)c->control_steps * MW_CONTROL_DT_S;
        l->learning_runs += 1;
        l->runs_on_board += 1;
    }
    for (i = 0; i < MW_OUT_SIZE; ++i) {
        c->out[i] = 0.0;
    }
    c->ticks = 0;
    c->x0 = mw_hip_x(c, r);
    c->pw0 = c->ks[MW_KS_POSITIVE_WORK];
    if (outcome == MW_GOING) {
        mw_set_torque(c);
        mw_decision_work(c);
    } else {
        c->outcome = outcome;
        c->stopped = 1;
        c->torque_nm = 0.0;
    }
}

/* ------------------------------------------------------------------ what was learned, saved */
typedef struct {
    int (*write)(void *ctx, const void *data, size_t n);
    void *ctx;
    int failed;
} mw_sink;

static void mw_put(mw_sink *s, const void *data, size_t n)
{
    if (!s->failed && s->write(s->ctx, data, n) != 0) {
        s->failed = 1;
    }
}

static void mw_puts(mw_sink *s, const char *text)
{
    mw_put(s, text, strlen(text));
}

static void mw_put_uint(mw_sink *s, uint64_t v)
{
    char digits[24];
    int n = 0;
    do {
        digits[sizeof digits - 1 - n++] = (char)('0' + (int)(v % 10u));
        v /= 10u;
    } while (v != 0u);
    mw_put(s, &digits[sizeof digits - n], (size_t)n);
}

/* A quoted "0x" and 16 hex digits per word. */
static void mw_put_hex(mw_sink *s, const uint64_t *words, int n_words)
{
    static const char hex[] = "0123456789abcdef";
    char text[2 + 16 * 2 + 2];
    int w, k, n = 0;
    text[n++] = '"';
    text[n++] = '0';
    text[n++] = 'x';
    for (w = 0; w < n_words; ++w) {
        for (k = 15; k >= 0; --k) {
            text[n++] = hex[(words[w] >> (4 * k)) & 0xfu];
        }
    }
    text[n++] = '"';
    mw_put(s, text, (size_t)n);
}

static void mw_field(mw_sink *s, const char *name)
{
    mw_puts(s, ", \"");
    mw_puts(s, name);
    mw_puts(s, "\": ");
}

int mw_save_state(mw_controller *c, int (*write)(void *ctx, const void *data, size_t n), void *ctx)
{
    const mw_learner *l = &c->learn;
    const uint16_t probe = 1;
    mw_sink s;
    uint64_t bits, words[2], sum = 0;
    uint32_t i;
    mw_settle(c);
    s.write = write;
    s.ctx = ctx;
    s.failed = 0;
    /* The table's checksum (metawalker.runtime.robotstate.table_checksum). */
    for (i = 0; i < MW_TABLE_SIZE; ++i) {
        double w = (double)mw_weights[i];
        memcpy(&bits, &w, sizeof bits);
        sum += mw_mix(bits ^ ((uint64_t)i + 1u) * MW_GOLDEN);
    }
    mw_puts(&s, "metawalker-robot-state 1\n{\"policy\": ");
    mw_puts(&s, mw_policy_json);
    memcpy(&bits, &l->learning_time_s, sizeof bits);
    mw_field(&s, "learning_time_s_bits");
    mw_put_hex(&s, &bits, 1);
    mw_field(&s, "learning_runs");
    mw_put_uint(&s, (uint64_t)l->learning_runs);
    mw_field(&s, "runs_on_board");
    mw_put_uint(&s, (uint64_t)l->runs_on_board);
    mw_field(&s, "discarded");
    mw_put_uint(&s, (uint64_t)l->discarded);
    mw_field(&s, "random_draws");
    mw_put_uint(&s, l->draws);
    words[0] = l->rng.state_hi;
    words[1] = l->rng.state_lo;
    mw_field(&s, "rng_state");
    mw_put_hex(&s, words, 2);
    words[0] = l->rng.inc_hi;
    words[1] = l->rng.inc_lo;
    mw_field(&s, "rng_inc");
    mw_put_hex(&s, words, 2);
    mw_field(&s, "table_size");
    mw_put_uint(&s, (uint64_t)MW_TABLE_SIZE);
    mw_field(&s, "table_bits");
    mw_put_uint(&s, (uint64_t)MW_WEIGHT_BITS);
    mw_field(&s, "byte_order");
    mw_puts(&s, *(const unsigned char *)&probe == 1 ? "\"little\"" : "\"big\"");
    mw_field(&s, "weights_checksum");
    mw_put_hex(&s, &sum, 1);
    mw_puts(&s, "}\n");
    for (i = 0; i < MW_TABLE_SIZE; ++i) {
        double w = (double)mw_weights[i];
        mw_put(&s, &w, sizeof w);
    }
    return s.failed;
}
#endif

mw_command mw_start(mw_controller *c, const mw_readings *r, int stance_right)
{
    int stance = stance_right ? 1 : 0;
#if MW_LEARNING
    mw_clear_trace(&c->learn);
    memset(c, 0, offsetof(mw_controller, learn));
#else
    memset(c, 0, sizeof *c);
#endif
    c->ks[MW_KS_STANCE] = stance;
    c->ks[stance == 0 ? MW_KS_SWITCH_L : MW_KS_SWITCH_R] = 1.0;
    c->ks[MW_KS_UNLATCH_TIMER] = -1.0;
    c->ks[MW_KS_SINCE_TOUCHDOWN] = 1.0;
    c->latches[0] = c->latches[1] = 1;
    c->prev = *r;
    mw_state(c, r);
#if MW_LEARNING
    c->x0 = mw_hip_x(c, r);
    if (!mw_state_finite(c->state)) {
        c->outcome = MW_END_BLEW_UP;
        c->stopped = 1;
        return mw_command_now(c);
    }
    mw_learn_step(c, 0.0, MW_BEGIN, mw_epsilon_at(c->learn.learning_time_s));
    mw_set_torque(c);
    mw_decision_work(c);
#else
    c->action = mw_greedy_action(c->state, NULL);
    mw_set_torque(c);
#endif
    return mw_command_now(c);
}

mw_command mw_physics_tick(mw_controller *c, const mw_readings *r)
{
    int fell;
#if MW_LEARNING
    double touchdowns = c->ks[MW_KS_TOUCHDOWNS];
#endif
#if MW_LEARNING
    mw_move(&c->learn, MW_TRACE_SLICE);
#endif
    if (c->stopped) {
        return mw_command_now(c);
    }
    fell = mw_logic_tick(c, r);
#if MW_LEARNING
    if (c->ks[MW_KS_TOUCHDOWNS] != touchdowns) {
        /* Leg odometry: the new stance ankle is where the landing foot came down. */
        c->ankle_x += mw_step_length(&c->prev, (int)c->ks[MW_KS_STANCE]);
    }
#endif
    c->prev = *r;
    c->ticks += 1;
#if MW_RESIDUAL
    mw_set_torque(c); /* Meta's PD, at every hardware tick, on the new readings */
#endif
    if (fell) {
#if MW_LEARNING
        mw_end_control_step(c, r, MW_END_FELL);
#else
        c->outcome = MW_END_FELL;
        c->stopped = 1;
        c->torque_nm = 0.0;
#endif
    }
    return mw_command_now(c);
}

mw_command mw_control_tick_end(mw_controller *c, const mw_readings *r, int end)
{
    if (c->stopped) {
        return mw_command_now(c);
    }
#if MW_LEARNING
    mw_end_control_step(c, r, end);
#else
    mw_state(c, r);
    if (end != MW_GOING || !mw_state_finite(c->state)) {
        c->outcome = end != MW_GOING ? end : MW_END_BLEW_UP;
        c->stopped = 1;
        c->torque_nm = 0.0;
        return mw_command_now(c);
    }
    c->action = mw_greedy_action(c->state, NULL);
    mw_set_torque(c);
    {
        int i;
        for (i = 0; i < MW_OUT_SIZE; ++i) {
            c->out[i] = 0.0;
        }
    }
    c->ticks = 0;
#endif
    return mw_command_now(c);
}

mw_command mw_control_tick(mw_controller *c, const mw_readings *r)
{
    return mw_control_tick_end(c, r, MW_GOING);
}

mw_command mw_tick(mw_controller *c, const mw_readings *r)
{
    mw_command cmd = mw_physics_tick(c, r);
    if (!c->stopped && c->ticks == MW_TICKS_PER_CONTROL) {
        cmd = mw_control_tick(c, r);
    }
    return cmd;
}
