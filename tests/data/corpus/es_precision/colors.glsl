#pragma once
float color_of(float x) {  // ERROR: es, no default precision for float
    return x;
}
