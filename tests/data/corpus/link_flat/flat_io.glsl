#pragma once
out float v_layer;  // NOTE: vertex declaration
