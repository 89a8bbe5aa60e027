/* stream_test.c: replays the rail-stream input through the C ABI of rail-ffi and prints
 * one bit-pattern line per tick in the format of rail_stream::write_line, so that
 * .ci/firmware.sh can diff it against the Rust host and the firmware image. Also checks
 * the ABI's error paths. Exit status 0 when every check passed.
 *
 * Build (from the repository root, after `cargo build --release -p rail-ffi --features stream`):
 *   cc -std=c11 -Wall -Wextra -Werror -O2 -DRAIL_FFI_STREAM -I rail-ffi/include \
 *      rail-ffi/tests/c/stream_test.c target/release/librail_ffi.a -lpthread -ldl -lm -o stream_test
 */
#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "rail.h"

/* 21 KB and 24 KB: static, as firmware would keep them. */
static RailConfig cfg;
static RailController ctrl;

static int failures = 0;

#define CHECK(cond)                                                                    \
    do {                                                                               \
        if (!(cond)) {                                                                 \
            fprintf(stderr, "stream_test.c:%d: check failed: %s\n", __LINE__, #cond);  \
            failures++;                                                                \
        }                                                                              \
    } while (0)

/* IEEE bit pattern of x; every NaN prints as the canonical quiet NaN 0x7fc00000
 * (platforms disagree on the sign and payload of a NaN result). */
static uint32_t bits(float x) {
    uint32_t u;
    if (isnan(x)) {
        return 0x7fc00000u;
    }
    memcpy(&u, &x, sizeof u);
    return u;
}

static void print_line(const RailAudit *a, const RailFeedback *fb) {
    printf("%04" PRIu32 " u %08" PRIx32 " %08" PRIx32 " c", a->tick, bits(a->executed.steer),
           bits(a->executed.accel));
    for (int i = 0; i < 3; i++) {
        printf(" %08" PRIx32, bits(a->cues[i]));
    }
    printf(" irs %08" PRIx32 " ema %08" PRIx32 " alpha %08" PRIx32 " arm ", bits(a->irs),
           bits(a->irs_ema), bits(a->alpha));
    if (a->has_arm) {
        printf("%02x", (unsigned)a->arm);
    } else {
        printf("--");
    }
    printf(" p %08" PRIx32 " dom %u z", bits(a->arm_probability), (unsigned)a->dominant);
    for (int k = 0; k < RAIL_ARMS; k++) {
        printf(" %08" PRIx32, bits(a->scores[k]));
    }
    printf(" f %08" PRIx32 " fb %u %u\n", a->flags, (unsigned)fb->successes, (unsigned)fb->failures);
}

/* The ABI's refusals: nulls, an uninitialised controller, a bad config field. */
static void check_errors(void) {
    RailStepInput in;
    RailAction u;
    RailAudit audit;
    uint8_t takeover = 0;
    RailConfigError err;

    CHECK(rail_controller_size() == sizeof(RailController));
    CHECK(rail_controller_align() == _Alignof(RailController));

    /* Zeroed static storage is "not initialised". */
    memset(&ctrl, 0, sizeof ctrl);
    CHECK(rail_stream_tick(0, &in, &takeover) == RAIL_OK);
    CHECK(rail_step(&ctrl, &in, &u, NULL) == RAIL_ERR_NOT_INITIALISED);
    CHECK(rail_feedback(&ctrl, 0, NULL) == RAIL_ERR_NOT_INITIALISED);
    CHECK(rail_last_audit(&ctrl, &audit) == RAIL_ERR_NOT_INITIALISED);

    CHECK(rail_config_default(NULL) == RAIL_ERR_NULL);
    CHECK(rail_config_default(&cfg) == RAIL_OK);
    CHECK(rail_init(NULL, &cfg, NULL) == RAIL_ERR_NULL);
    CHECK(rail_init(&ctrl, NULL, NULL) == RAIL_ERR_NULL);

    /* A config error names its field. */
    cfg.ttc.tau = -1.0f;
    CHECK(rail_init(&ctrl, &cfg, &err) == RAIL_ERR_INVALID_CONFIG);
    CHECK(err.field == RAIL_CONFIG_FIELD_TTC_TAU);
    CHECK(err.kind == RAIL_CONFIG_ERROR_KIND_NOT_POSITIVE);
    CHECK(err.index == -1);
    CHECK(strcmp(rail_config_field_name(err.field), "ttc.tau") == 0);
    CHECK(strcmp(rail_config_field_allowed(err.field), "finite and > 0") == 0);
    CHECK(rail_step(&ctrl, &in, &u, NULL) == RAIL_ERR_NOT_INITIALISED);

    CHECK(rail_config_default(&cfg) == RAIL_OK);
    cfg.ood.whitening[7][7] = 0.0f;
    CHECK(rail_init(&ctrl, &cfg, &err) == RAIL_ERR_INVALID_CONFIG);
    CHECK(err.field == RAIL_CONFIG_FIELD_OOD_WHITENING && err.index == 7);

    CHECK(rail_config_default(&cfg) == RAIL_OK);
    cfg.bandit.arms[4].shield = 7;
    CHECK(rail_init(&ctrl, &cfg, &err) == RAIL_ERR_INVALID_CONFIG);
    CHECK(err.field == RAIL_CONFIG_FIELD_BANDIT_ARMS_SHIELD);
    CHECK(err.kind == RAIL_CONFIG_ERROR_KIND_OUT_OF_RANGE);
    CHECK(err.index == 4);

    /* The parameter structs are rail-core's own. */
    CHECK(rail_config_default(&cfg) == RAIL_OK);
    CHECK(cfg.authority.tau == 0.3f && cfg.shields.speed_cap.v_high == 15.0f);
    CHECK(cfg.bandit.arms[5].shield == RAIL_SHIELD_BRAKE_BIAS && cfg.bandit.theta0[5][1] == 2.0f);
    cfg.shields.steering_guard.wheelbase = 0.0f;
    CHECK(rail_init(&ctrl, &cfg, &err) == RAIL_ERR_INVALID_CONFIG);
    CHECK(err.field == RAIL_CONFIG_FIELD_SHIELDS_STEERING_GUARD_WHEELBASE);

    CHECK(rail_config_default(&cfg) == RAIL_OK);
    CHECK(rail_init(&ctrl, &cfg, &err) == RAIL_OK);
    CHECK(err.field == RAIL_FIELD_NONE && err.kind == RAIL_CONFIG_OK);
    CHECK(rail_last_audit(&ctrl, &audit) == RAIL_ERR_OUT_OF_RANGE);
    CHECK(rail_step(NULL, &in, &u, NULL) == RAIL_ERR_NULL);
    CHECK(rail_step(&ctrl, NULL, &u, NULL) == RAIL_ERR_NULL);
    CHECK(rail_step(&ctrl, &in, NULL, NULL) == RAIL_ERR_NULL);
    CHECK(rail_step(&ctrl, &in, &u, NULL) == RAIL_OK);
    CHECK(rail_last_audit(&ctrl, &audit) == RAIL_OK);
    CHECK(audit.tick == 1);
    CHECK(u.steer >= -1.0f && u.steer <= 1.0f && u.accel >= -1.0f && u.accel <= 1.0f);
    CHECK(rail_reset(&ctrl) == RAIL_OK);
    CHECK(rail_last_audit(&ctrl, &audit) == RAIL_ERR_OUT_OF_RANGE);
    CHECK(rail_stream_tick(rail_stream_len(), &in, &takeover) == RAIL_ERR_OUT_OF_RANGE);
    CHECK(strcmp(rail_status_name(RAIL_ERR_NULL), "RAIL_ERR_NULL") == 0);
}

int main(void) {
    RailConfigError err;
    RailStepInput in;
    RailAction u;
    RailAudit audit;
    RailFeedback fb;
    uint8_t takeover;

    check_errors();

    if (rail_stream_config(&cfg) != RAIL_OK || rail_init(&ctrl, &cfg, &err) != RAIL_OK) {
        fprintf(stderr, "stream config rejected: field %s\n", rail_config_field_name(err.field));
        return 1;
    }
    printf("# rail-ffi C test: stream of %" PRIu32 " ticks\n", rail_stream_len());
    for (uint32_t i = 0; i < rail_stream_len(); i++) {
        RailAudit last;
        CHECK(rail_stream_tick(i, &in, &takeover) == RAIL_OK);
        CHECK(rail_step(&ctrl, &in, &u, &audit) == RAIL_OK);
        CHECK(rail_feedback(&ctrl, takeover, &fb) == RAIL_OK);
        CHECK(rail_last_audit(&ctrl, &last) == RAIL_OK && memcmp(&last.tick, &audit.tick, 4) == 0);
        CHECK(bits(u.steer) == bits(audit.executed.steer) && bits(u.accel) == bits(audit.executed.accel));
        CHECK(isfinite(u.steer) && isfinite(u.accel));
        print_line(&audit, &fb);
    }
    printf("# rail-ffi C test: %d failed checks\n", failures);
    return failures == 0 ? 0 : 1;
}
