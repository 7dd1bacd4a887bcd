#pragma once
#ifdef GL_ES
float platform_value() {
    return es_only_missing;  // ERROR: undeclared 'es_only_missing', only in the GL_ES branch
}
#else
float platform_value() {
    return desktop_only_missing;  // ERROR: undeclared 'desktop_only_missing', only in the desktop branch
}
#endif
