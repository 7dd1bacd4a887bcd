#pragma once
flat in float v_layer;  // ERROR: link, flat input for a smooth output
