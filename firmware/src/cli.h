/*
 * cli.h - command-line parsing for cocontour-node and servo-replay.
 *
 * Pure: no printing, no exit. On error the parsers write one line naming the
 * option ("--kp: expected a positive number, got 'x'") into err, and the
 * program's main() prints "<prog>: error: <err>", the usage, and exits 2.
 * Options take their value as "--opt VALUE" or "--opt=VALUE"; a repeated
 * option keeps the last value.
 */
#ifndef COCONTOUR_CLI_H
#define COCONTOUR_CLI_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "compiler.h"
#include "node.h"

#define CLI_ERROR_MAX 256
#define CLI_TS_US_MAX 1000000u   /* 1 s */

typedef struct {
    node_config_t node;
    const char *channel;     /* points into argv (or the default "vcan0") */
    bool help;               /* -h / --help given: print usage, exit 0 */
    bool pin_cpu;            /* --pin-cpu: stay on the starting CPU (port_pin_cpu()) */
} cli_node_options_t;

typedef struct {
    double kp_per_s;
    double kv_per_s;
    uint32_t ts_us;
    bool help;
} cli_replay_options_t;

extern const char cli_node_usage[];
extern const char cli_replay_usage[];

/* Returns 0, or -1 with a message in err. */
COCO_NODISCARD int cli_parse_node(cli_node_options_t *opt, int argc, const char *const argv[],
                                  char *err, size_t err_size);
COCO_NODISCARD int cli_parse_replay(cli_replay_options_t *opt, int argc, const char *const argv[],
                                    char *err, size_t err_size);

/*
 * A finite double > 0 (allow_zero: >= 0) filling all of text. Returns 0 or
 * -1 with a message naming option in err.
 */
COCO_NODISCARD int cli_parse_positive(const char *option, const char *text, bool allow_zero,
                                      double *out, char *err, size_t err_size);

/* A decimal integer in [min, max] filling all of text. */
COCO_NODISCARD int cli_parse_uint(const char *option, const char *text, uint32_t min, uint32_t max,
                                  uint32_t *out, char *err, size_t err_size);

#endif /* COCONTOUR_CLI_H */
