#pragma once
out highp float v_height;  // NOTE: vertex declaration
