#pragma once
float b_value() {
    return 1.0 2.0;  // ERROR: syntax, two constants in a row
}
