#pragma once
float curve(float x) {
    return pow(x, curve_gamma);  // ERROR: undeclared 'curve_gamma'
}
