/* Decimal parsing and exact limit comparisons: see decimal.h. */
#include "decimal.h"

#define DECIMALS 6

bool decimal_parse(const char *word, decimal_t *out)
{
    const char *p = word;
    out->negative = false;
    if (*p == '+' || *p == '-')
        out->negative = *p++ == '-';
    uint32_t micro = 0;
    uint8_t digits = 0, fraction_digits = 0;
    bool point = false, saturated = false;
    out->inexact = false;
    for (; *p; p++) {
        if (*p == '.') {
            if (point)
                return false;
            point = true;
            continue;
        }
        if (*p < '0' || *p > '9')
            return false;
        uint8_t digit = (uint8_t)(*p - '0');
        digits++;
        if (point && fraction_digits == DECIMALS) {
            out->inexact |= digit != 0;
            continue;
        }
        fraction_digits += point;
        /* micro holds the digits read so far; at most six decimals are kept, so it never
         * exceeds the final value in millionths and saturating here is exact */
        if (micro > (DECIMAL_SATURATION - 9) / 10)
            saturated = true;
        if (!saturated)
            micro = micro * 10 + digit;
    }
    if (!digits)
        return false;
    /* scale the integer part and the fraction read so far to millionths */
    for (; fraction_digits < DECIMALS && !saturated; fraction_digits++) {
        if (micro > DECIMAL_SATURATION / 10)
            saturated = true;
        else
            micro *= 10;
    }
    if (saturated || micro > DECIMAL_SATURATION)
        micro = DECIMAL_SATURATION;
    out->micro = out->negative ? -(int32_t)micro : (int32_t)micro;
    return true;
}

bool decimal_above(const decimal_t *d, int32_t limit_micro)
{
    return d->micro > limit_micro || (d->micro == limit_micro && d->inexact && !d->negative);
}

bool decimal_below(const decimal_t *d, int32_t limit_micro)
{
    return d->micro < limit_micro || (d->micro == limit_micro && d->inexact && d->negative);
}

int32_t decimal_divide_round(const decimal_t *d, int32_t divisor_micro)
{
    int32_t magnitude = d->micro < 0 ? -d->micro : d->micro;
    int32_t quotient = magnitude / divisor_micro;
    int32_t twice_rest = 2 * (magnitude % divisor_micro);
    if (twice_rest > divisor_micro ||
        (twice_rest == divisor_micro && (d->inexact || (quotient & 1))))
        quotient++;
    return d->micro < 0 ? -quotient : quotient;
}

int32_t decimal_round(const decimal_t *d, uint8_t decimals)
{
    int32_t divisor = 1;
    for (uint8_t i = decimals; i < DECIMALS; i++)
        divisor *= 10;
    return decimal_divide_round(d, divisor);
}
