"""A generated, valid GLSL include corpus: guarded files, #if blocks, a random include DAG."""

from __future__ import annotations

import os
import random

FEATURES = ("FEATURE_A", "FEATURE_B", "FEATURE_C", "QUALITY")


def _library_file(rng: random.Random, k: int, includes: list[int], lines: int) -> str:
    guard = f"LIB{k:02d}_GLSL"
    out = [f"// lib{k:02d}.glsl: generated benchmark library file", f"#ifndef {guard}", f"#define {guard}"]
    out += [f'#include "lib{j:02d}.glsl"' for j in includes]
    out.append(f"const float k{k}_scale = {rng.uniform(0.5, 2.0):.4f};")
    n = 0
    while len(out) < lines - 1:
        name = f"f{k}_{n}"
        feature = rng.choice(FEATURES)
        callee = f"f{includes[0]}_0(x)" if includes and n == 0 else "x"
        if feature == "QUALITY":
            out += [f"#if QUALITY > {rng.randint(0, 3)}"]
        else:
            out += [f"#ifdef {feature}"]
        out += [
            f"float {name}(float x) {{",
            "    /* the costly path */",
            f"    float y = {callee} * k{k}_scale + {rng.uniform(-1, 1):.3f};",
            "    y = y * y + 0.5;",
            "    return clamp(y, 0.0, 1.0);",
            "}",
            "#else",
            f"float {name}(float x) {{ return x * k{k}_scale; }}  // cheap path",
            "#endif",
            "",
        ]
        n += 1
    out.append("#endif")
    return "\n".join(out) + "\n"


def write_corpus(folder: str, files: int = 40, lines_per_file: int = 125, seed: int = 1) -> str:
    """Write lib00..libNN.glsl and main.frag under ``folder``; returns main.frag's path."""
    rng = random.Random(seed)
    os.makedirs(folder, exist_ok=True)
    for k in range(files):
        includes = sorted(rng.sample(range(k), min(k, rng.randint(0, 3)))) if k else []
        with open(os.path.join(folder, f"lib{k:02d}.glsl"), "w") as fh:
            fh.write(_library_file(rng, k, includes, lines_per_file))
    tops = list(range(files - 8, files))
    main = ["#version 330", "#extension GL_GOOGLE_include_directive : require"]
    main += [f'#include "lib{k:02d}.glsl"' for k in tops]
    main += ["out vec4 color;", "void main() {", "    float v = 0.0;"]
    main += [f"    v += f{k}_0(v + {0.1 * k:.1f});" for k in tops]
    main += ["    color = vec4(v);", "}"]
    path = os.path.join(folder, "main.frag")
    with open(path, "w") as fh:
        fh.write("\n".join(main) + "\n")
    return path


def corpus_lines(folder: str) -> int:
    total = 0
    for name in os.listdir(folder):
        with open(os.path.join(folder, name)) as fh:
            total += sum(1 for _ in fh)
    return total
