#pragma once
float lf_value() {
    return lf_missing;  // ERROR: undeclared 'lf_missing'
}
