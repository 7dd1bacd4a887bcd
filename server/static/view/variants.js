// variants.js: a served manifest's variants in either format, for /view and /live.
//   "shaderkit-bundle/1": every variant lists its stage texts (blob hashes) per target;
//   "shaderkit-matrix-bundle/1" (serve --variants all): one residual text per stage and a
//   variant table; a variant's source is its residual with the define lines set to its values
//   (no line moves, so the residual's origin map maps the driver's errors for every variant).

export const MATRIX_FORMAT = "shaderkit-matrix-bundle/1";

// the variant name the manifest uses: "A=1,B=0", axes sorted
const nameOf = (values) => Object.keys(values).sort().map((a) => `${a}=${values[a]}`).join(",");

function matrixCode(entry, values) {     // shaderkit.bundle.variant_code
  const idx = entry.order.map((a) => entry.axes[a].values.indexOf(values[a]));
  if (idx.some((i) => i < 0)) return null;
  const wide = entry.order.some((a) => entry.axes[a].values.length > 36);
  return wide ? idx.join(".") : idx.map((i) => i.toString(36)).join("");
}

function matrixValues(entry, code) {
  const wide = entry.order.some((a) => entry.axes[a].values.length > 36);
  const digits = wide ? code.split(".") : code.split("");
  return Object.fromEntries(entry.order.map((a, k) => [a, entry.axes[a].values[parseInt(digits[k], wide ? 10 : 36)]]));
}

function defaults(entry) {
  return Object.fromEntries(Object.entries(entry.axes || {}).map(([a, spec]) => [a, spec.default]));
}

// {variant, program, stages: {stage: hash}, values (matrix only) or null} of one variant
function row(doc, entry, target, variant, values) {
  if (doc.format === MATRIX_FORMAT) {
    const at = entry.targets && entry.targets[target];
    const code = at ? matrixCode(entry, values) : null;
    const index = code === null ? undefined : at.variants[code];
    return index === undefined ? null : { variant, program: at.programs[index], stages: at.stages, values };
  }
  const per = entry.variants && entry.variants[variant];
  const t = per && per[target];
  return t ? { variant, program: t.program, stages: t.stages, values: null } : null;
}

// the variant drawn by default: every axis at its default (else the first listed)
export function defaultVariant(doc, entry, target) {
  const values = defaults(entry);
  const exact = row(doc, entry, target, nameOf(values), values);
  if (exact) return exact;
  if (doc.format === MATRIX_FORMAT) {
    const at = entry.targets && entry.targets[target];
    const first = at && Object.keys(at.variants).sort()[0];
    if (first === undefined) return null;
    const v = matrixValues(entry, first);
    return row(doc, entry, target, nameOf(v), v);
  }
  const isDefault = (key) => key.split(",").filter(Boolean).every((pair) => {
    const [axis, value] = pair.split("=");
    return !(axis in values) || String(values[axis]) === value;
  });
  const keys = Object.keys(entry.variants || {});
  const name = keys.find(isDefault) || keys[0];
  return name === undefined ? null : row(doc, entry, target, name, null);
}

// every variant of a program at target; a matrix lists one per program identity (its table can
// hold many thousands of variants), the default variant's where it is one of them
export function programVariants(doc, entry, target) {
  if (doc.format !== MATRIX_FORMAT) {
    return Object.keys(entry.variants || {}).sort().map((v) => row(doc, entry, target, v, null)).filter(Boolean);
  }
  const at = entry.targets && entry.targets[target];
  if (!at) return [];
  const first = defaultVariant(doc, entry, target);
  const seen = new Set(first ? [first.program] : []);
  const out = first ? [first] : [];
  for (const code of Object.keys(at.variants).sort()) {
    const program = at.programs[at.variants[code]];
    if (seen.has(program)) continue;
    seen.add(program);
    const v = matrixValues(entry, code);
    out.push(row(doc, entry, target, nameOf(v), v));
  }
  return out;
}

// the source a driver gets for one stage of a row: the blob, or the residual with its defines set
export function stageSource(doc, hash, text, values) {
  if (!values) return text;
  const lines = text.split("\n");
  for (const [axis, line] of Object.entries(doc.residuals[hash].defines)) lines[line - 1] = `#define ${axis} ${values[axis]}`;
  return lines.join("\n");
}

// the variant of a program for a frame's axis values (one value per axis for all programs: the
// program's own axes are taken, one missing from `values` at its default), or null where the
// manifest does not list it (a matrix's table holds only the variants its sets and toggles reach)
export function variantFor(doc, entry, target, values) {
  const own = defaults(entry);
  for (const axis of Object.keys(own)) if (axis in values) own[axis] = values[axis];
  return row(doc, entry, target, nameOf(own), doc.format === MATRIX_FORMAT ? own : null);
}
