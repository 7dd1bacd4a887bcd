#pragma once
float inner() {
    float a = 1.0;
    a = a * * 2.0;  // ERROR: syntax, '* *'
    return a;
}
