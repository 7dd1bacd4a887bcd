#pragma once
// Included from util/a.glsl first, then from util/b.glsl and main.frag: one copy.
float shared_value() {
    return shared_missing;  // ERROR: undeclared 'shared_missing'
}
