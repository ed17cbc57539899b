/* Decimal numbers as the protocol writes them. A word is accepted exactly when the
 * emulator's parse_number accepts it: an optional sign, digits with at most one '.', at
 * least one digit ("+5", "5.", ".5" yes; "nan", "1e3", "-", "." no). */
#ifndef DECIMAL_H
#define DECIMAL_H

#include <stdbool.h>
#include <stdint.h>

#define DECIMAL_SATURATION 2000000000L /* millionths: 2000 units, beyond every limit */

typedef struct {
    int32_t micro;  /* the value in millionths, truncated toward zero and saturated */
    bool negative;  /* the word had a '-' (so -0.0000001 is below zero) */
    bool inexact;   /* nonzero digits beyond the sixth decimal were cut off */
} decimal_t;

bool decimal_parse(const char *word, decimal_t *out);

/* Exact comparisons with a limit given in millionths. */
bool decimal_above(const decimal_t *d, int32_t limit_micro);
bool decimal_below(const decimal_t *d, int32_t limit_micro);

/* The value in units of 10^-decimals (decimals <= 6), rounded to nearest, ties to even as
 * Python's round() does. */
int32_t decimal_round(const decimal_t *d, uint8_t decimals);

/* The value divided by `divisor` millionths, rounded to nearest, ties to even: the
 * microstep for a position (divisor = mm per step in millionths of a mm). */
int32_t decimal_divide_round(const decimal_t *d, int32_t divisor_micro);

#endif
