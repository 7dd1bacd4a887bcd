"""``cli.py bench preprocess``: our preprocessor against glslang -E, pcpp and Mesa's compile.

One run, one generated corpus (40 include files, ~5,000 lines); every figure is a median of
repeats in this process, and every speed is also given as a ratio to ours.  The accuracy
column says whether each tool's output has the same token stream as glslang -E of the
original sources (the oracle for macro semantics).
"""

from __future__ import annotations

import argparse
import io
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

from benchmarks import save_results, stage, steps, tick
from benchmarks.corpus import corpus_lines, write_corpus

DEFINES = {"FEATURE_A": "1", "QUALITY": "2"}


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
        tick()
    return statistics.median(times) * 1000.0


def step_count(repeats: int) -> int:
    """The ticks of ``measure``: each timed call (ours four ways, then glslang, pcpp, Mesa;
    a tool that is missing ticks its share at once)."""
    return 4 * repeats + 3 * max(5, repeats // 3)


def measure(repeats: int = 30) -> dict:
    with tempfile.TemporaryDirectory(prefix="shaderkit-bench-") as tmp:
        return _measure(write_corpus(tmp), repeats)


def _measure(main: str, repeats: int) -> dict:
    from shaderkit import Preprocessor
    from shaderkit.oracle import glslang_path, glslang_preprocess, glslang_preprocess_text, token_stream

    folder = os.path.dirname(main)
    res: dict = {"corpus": {"files": len(os.listdir(folder)), "lines": corpus_lines(folder)},
                 "defines": DEFINES, "repeats": repeats, "ms": {}, "same_tokens_as_oracle": {}}

    warm_pp = Preprocessor()
    unit = warm_pp.preprocess(main, defines=DEFINES)
    res["output_lines"] = len(unit.lines)
    stage("ours")
    res["ms"]["ours_cold"] = _median_ms(lambda: Preprocessor().preprocess(main, defines=DEFINES), repeats)

    def warm_walk():   # the walk of an unchanged tree (scans cached, include walks replayed)
        warm_pp.last_units.clear()
        return warm_pp.preprocess(main, defines=DEFINES)
    res["ms"]["ours_warm"] = _median_ms(warm_walk, repeats)
    res["ms"]["ours_unchanged"] = _median_ms(lambda: warm_pp.preprocess(main, defines=DEFINES), repeats)
    res["ms"]["ours_after_leaf_edit"], res["leaf_edit"] = _after_leaf_edit(warm_pp, main, repeats)

    few = max(5, repeats // 3)
    stage("glslang -E")
    glslang_path()
    cmd_defines = [f"-D{k}={v}" for k, v in DEFINES.items()]
    res["ms"]["glslang_E_process"] = _median_ms(lambda: subprocess.run(
        ["glslangValidator", "-E", *cmd_defines, main], capture_output=True, check=True),
        few)
    rc, oracle_text = glslang_preprocess(main, defines=DEFINES)
    oracle = token_stream(oracle_text)
    _, ours_through_oracle = glslang_preprocess_text(unit.text)
    res["same_tokens_as_oracle"]["ours"] = token_stream(ours_through_oracle) == oracle

    try:
        import pcpp
    except ImportError:
        res["ms"]["pcpp"] = None
        tick(few)
    else:
        stage("pcpp")
        def run_pcpp():
            p = pcpp.Preprocessor()
            p.line_directive = None
            p.add_path(folder)
            for k, v in DEFINES.items():
                p.define(f"{k} {v}")
            with open(main) as fh:
                p.parse(fh.read(), main)
            out = io.StringIO()
            p.write(out)
            return out.getvalue()
        res["ms"]["pcpp"] = _median_ms(run_pcpp, few)
        res["same_tokens_as_oracle"]["pcpp"] = token_stream(run_pcpp()) == oracle

    try:
        from shaderkit.gl import create_context
        ctx = create_context()
    except Exception as err:  # a machine without GL still gets the other figures
        res["ms"]["mesa_compile"] = None
        res["mesa_error"] = str(err)
        tick(few)
    else:
        stage("Mesa compile")
        vert = "#version 330\nvoid main() { gl_Position = vec4(0.0); }\n"

        nonce = iter(range(10**9))

        def compile_once():  # a fresh comment per compile defeats Mesa's shader cache
            text = unit.text + f"// nonce {next(nonce)} {time.time_ns()}\n"
            ctx.program(vertex_shader=vert, fragment_shader=text).release()
        res["ms"]["mesa_compile"] = _median_ms(compile_once, few)
        res["gl_renderer"] = ctx.info.get("GL_RENDERER")
        ctx.release()

    ours = res["ms"]["ours_warm"]
    cold = res["ms"]["ours_cold"]
    res["ratios_vs_ours_warm"] = {k: (v / ours if v else None) for k, v in res["ms"].items()}
    res["ratios_vs_ours_cold"] = {k: (v / cold if v else None) for k, v in res["ms"].items()}
    # the ratios assumed glslang -E ~75 ms and pcpp ~140 ms against a 2 ms warm run
    res["targets"] = {"warm_ms<=2": ours <= 2.0, "cold_ms<=10": cold <= 10.0,
                      "glslang>=30x_warm": res["ms"]["glslang_E_process"] / ours >= 30,
                      "glslang>=30x_after_leaf_edit":
                          res["ms"]["glslang_E_process"] / res["ms"]["ours_after_leaf_edit"] >= 30,
                      "pcpp>=50x_warm": bool(res["ms"]["pcpp"]) and res["ms"]["pcpp"] / ours >= 50}
    return res


def _after_leaf_edit(pp, main: str, repeats: int) -> tuple[float, dict]:
    """A code-only edit of lib00.glsl (which most files include) before each call: the path a
    save takes.  Only the preprocess call is timed (it re-reads and scans the edited file)."""
    folder = os.path.dirname(main)
    leaf = os.path.join(folder, "lib00.glsl")
    includers = sum('#include "lib00.glsl"' in open(os.path.join(folder, f)).read() for f in os.listdir(folder))
    original = open(leaf).read()
    times, spliced = [], 0
    try:
        for k in range(repeats):
            with open(leaf, "w") as fh:
                fh.write(original.replace("const float k0_scale = ", f"const float k0_scale = 0.{k:04d} + "))
            os.utime(leaf, ns=(k + 1, 10**18 + k))   # a new stat even within one clock tick
            before = dict(pp.last_units)
            t0 = time.perf_counter()
            unit = pp.preprocess(main, defines=DEFINES)
            times.append(time.perf_counter() - t0)
            spliced += unit is not next(iter(before.values()))[0]
            assert f"0.{k:04d} + " in unit.text
            tick()
    finally:
        with open(leaf, "w") as fh:
            fh.write(original)
    return statistics.median(times) * 1000.0, {"file": "lib00.glsl", "direct_includers": includers,
                                               "calls": repeats}


def render_table(res: dict) -> str:
    rows = [f"corpus: {res['corpus']['files']} files, {res['corpus']['lines']} lines -> "
            f"{res['output_lines']} output lines; median of {res['repeats']}",
            f"{'tool':<22}{'ms':>10}{'x ours warm':>13}{'x ours cold':>13}  same tokens as oracle"]
    same = res["same_tokens_as_oracle"]
    for key, ms in res["ms"].items():
        if ms is None:
            rows.append(f"{key:<22}{'n/a':>10}")
            continue
        tok = {"ours_cold": same.get("ours"), "ours_warm": same.get("ours"),
               "ours_unchanged": same.get("ours"), "ours_after_leaf_edit": "= fresh walk (test_splice.py)",
               "pcpp": same.get("pcpp")}.get(key, "oracle" if key.startswith("glslang") else "-")
        rows.append(f"{key:<22}{ms:>10.2f}{res['ratios_vs_ours_warm'][key]:>13.1f}"
                    f"{res['ratios_vs_ours_cold'][key]:>13.1f}  {tok}")
    rows.append("targets: " + ", ".join(f"{k} {'ok' if v else 'MISSED'}" for k, v in res["targets"].items()))
    return "\n".join(rows)


def main(argv) -> int:
    parser = argparse.ArgumentParser(prog="shaderkit bench preprocess")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args(argv)
    with steps("preprocess", step_count(args.repeats), "call"):
        res = measure(args.repeats)
    save_results("preprocess", res)
    print(json.dumps(res) if args.json else render_table(res))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
