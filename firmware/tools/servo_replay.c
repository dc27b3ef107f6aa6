/*
 * servo_replay.c - servo-replay: the node's joint servo model, one joint,
 * driven from stdin, so the host's Python reference can be compared with the
 * firmware's difference equation.
 *
 *   stdin   one setpoint u_k per line (rad, any strtod() number)
 *   stdout  one output y_k per line, "%.17g": y_0 = u_0 (the servo starts at
 *           rest at its first setpoint), then y_{k+1} = C (Phi x_k + Gamma u_k)
 *
 * This is exactly the timing of TPDO1 (proto/README.md): y_k is sampled at
 * SYNC k, before u_k acts. Output is line-buffered so a caller may also talk
 * to it one line at a time. Exit: 0, 1 on bad input or an output error, 2 on
 * bad arguments.
 */
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cli.h"
#include "servo.h"

#define PROG "servo-replay"
#define LINE_MAX_CHARS 256

/* Trailing whitespace (and the newline) is allowed after the number. */
static int parse_setpoint(const char *line, double *u_rad)
{
    char *end = NULL;
    errno = 0;
    const double v = strtod(line, &end);
    if (end == line || errno == ERANGE || !isfinite(v)) {
        return -1;
    }
    while (*end == ' ' || *end == '\t' || *end == '\r' || *end == '\n') {
        end++;
    }
    if (*end != '\0') {
        return -1;
    }
    *u_rad = v;
    return 0;
}

int main(int argc, char *argv[])
{
    cli_replay_options_t opt;
    char err[CLI_ERROR_MAX];
    if (cli_parse_replay(&opt, argc, (const char *const *)argv, err, sizeof(err)) != 0) {
        fprintf(stderr, PROG ": error: %s\n%s", err, cli_replay_usage);
        return 2;
    }
    if (opt.help) {
        fputs(cli_replay_usage, stdout);
        return 0;
    }
    servo_t servo;
    if (servo_init(&servo, opt.kp_per_s, opt.kv_per_s, (double)opt.ts_us / 1e6) != 0) {
        fprintf(stderr, PROG ": error: invalid servo parameters\n");
        return 2;
    }
    if (setvbuf(stdout, NULL, _IOLBF, 0) != 0) {
        perror(PROG ": setvbuf");
        return 1;
    }

    char line[LINE_MAX_CHARS];
    unsigned long line_no = 0;
    while (fgets(line, sizeof(line), stdin) != NULL) {
        line_no++;
        const size_t len = strlen(line);
        if (len == sizeof(line) - 1 && line[len - 1] != '\n') {
            fprintf(stderr, PROG ": error: stdin line %lu: longer than %d characters\n", line_no,
                    LINE_MAX_CHARS - 2);
            return 1;
        }
        double u_rad;
        if (parse_setpoint(line, &u_rad) != 0) {
            line[strcspn(line, "\r\n")] = '\0';
            fprintf(stderr, PROG ": error: stdin line %lu: expected one finite number, got '%s'\n",
                    line_no, line);
            return 1;
        }
        if (line_no == 1) {
            servo_reset(&servo, u_rad);
        }
        if (printf("%.17g\n", servo_position_rad(&servo)) < 0) {
            perror(PROG ": stdout");
            return 1;
        }
        (void)servo_step(&servo, u_rad);
    }
    if (ferror(stdin)) {
        perror(PROG ": stdin");
        return 1;
    }
    if (fflush(stdout) != 0 || ferror(stdout)) {
        perror(PROG ": stdout");
        return 1;
    }
    return 0;
}
