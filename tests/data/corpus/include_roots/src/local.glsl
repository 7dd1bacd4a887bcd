#pragma once
float local_value() {
    return local_missing;  // ERROR: undeclared 'local_missing'
}
