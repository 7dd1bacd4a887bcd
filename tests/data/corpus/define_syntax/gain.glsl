#pragma once
float gain(float x) {
    return x * GAIN;  // ERROR: syntax, the -D value has a stray ')'
}
