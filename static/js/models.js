// @ts-check
// The domain's vocabulary on the page: models and their submodels Gij (output i, input j),
// channel names and units, mismatches and the method names.

import { api } from './api.js';
import { fmt, isNum } from './format.js';
import { state } from './state.js';

/** @type {<T>(value: T) => T} */
export const clone = (value) => JSON.parse(JSON.stringify(value));
/** @type {(a: unknown, b: unknown) => boolean} */
export const sameList = (a, b) => Array.isArray(a) && Array.isArray(b) && a.length === b.length && a.every((x, i) => x === b[i]);

// Presets whose physical units are known (matched by their channel names).
const KNOWN_UNITS = [
  { inputs: ['R', 'S'], outputs: ['XD', 'XB'], time: 'min', inputUnits: ['lb/min', 'lb/min'], outputUnits: ['wt %', 'wt %'] },
  { inputs: ['R', 'S', 'P'], outputs: ['XD', 'XS', 'T19'], time: 'min', inputUnits: [], outputUnits: ['mole fraction', 'mole fraction', '°C'] },
];

/** @param {import('./types.js').Model | null} model @returns {import('./types.js').Units} */
export function unitsFor(model) {
  const given = model?.units;
  const known = model && KNOWN_UNITS.find((k) => sameList(k.inputs, model.inputs) && sameList(k.outputs, model.outputs));
  return {
    time: given?.time || (known ? known.time : 'time units'),
    input: (j) => given?.inputs?.[j] || (known && known.inputUnits[j]) || '',
    output: (i) => given?.outputs?.[i] || (known && known.outputUnits[i]) || '',
  };
}

/** @type {(model: import('./types.js').Model | null, j: number) => string} */
export const inputName = (model, j) => model?.inputs?.[j] || `u${j + 1}`;
/** @type {(model: import('./types.js').Model | null, i: number) => string} */
export const outputName = (model, i) => model?.outputs?.[i] || `y${i + 1}`;
/** `Gij` of 0-based indices. @type {(i: number, j: number) => string} */
export const subName = (i, j) => (i < 9 && j < 9 ? `G${i + 1}${j + 1}` : `G${i + 1}_${j + 1}`);
/** @type {(model: import('./types.js').Model) => { p: number, m: number }} */
export const dims = (model) => ({ p: model.submodels.length, m: model.submodels[0]?.length ?? 0 });
/** @type {(name: string, unit: string) => string} */
export const withUnit = (name, unit) => (unit ? `${name} (${unit})` : name);
/** @type {(sub: import('./types.js').Submodel | null | undefined) => boolean} */
export const isZeroPath = (sub) => !sub || (!sub.num && !sub.den && !sub.gain);

/**
 * A dataset column's CSV name in the model's words and units: `y1` → "y1: XD (wt %)".
 * @param {import('./types.js').Model | null} model @param {string} column @param {import('./types.js').Units} u
 * @returns {string}
 */
export function columnLabel(model, column, u) {
  if (column === 'k') return 'k (sample)';
  if (column === 't') return `t (${u.time})`;
  const match = /^(r|u|y|ym)(\d+)$/.exec(column);
  if (!match) return column;
  const k = Number(match[2]) - 1;
  if (match[1] === 'u') return `${column}: ${withUnit(inputName(model, k), u.input(k))}`;
  const output = withUnit(outputName(model, k), u.output(k));
  return `${column}: ${{ r: 'setpoint of ', y: '', ym: 'prediction of ' }[match[1]]}${output}`;
}

/** 0-based `[output, input]` of `Gij`, or null. @param {string} name @returns {[number, number] | null} */
export function parseSubName(name) {
  const m = /^G(\d)(\d)$/i.exec(name) || /^G(\d+)_(\d+)$/i.exec(name);
  return m ? [Number(m[1]) - 1, Number(m[2]) - 1] : null;
}

/** Labels of the analysis methods the service names in its reports and schema. */
export const METHOD_LABELS = {
  structured: 'structured re-identification',
  paper_arx: "the paper's partial correlation, ARX",
  paper_fir: "the paper's partial correlation, FIR",
};

/** A submodel as text: K·e^(−θs)/(τs+1) or num/den. @param {import('./types.js').Submodel | null} sub @param {string} timeUnit */
export function submodelText(sub, timeUnit) {
  if (!sub) return '—';
  if (sub.num || sub.den) {
    const poly = (c) => (c || []).map((x, k, all) => {
      const power = all.length - 1 - k;
      return `${fmt(x)}${power > 1 ? `s^${power}` : power === 1 ? 's' : ''}`;
    }).join(' + ');
    const delay = isNum(sub.delay) && sub.delay !== 0 ? ` · e^(−${fmt(sub.delay)}s)` : '';
    return `(${poly(sub.num)}) / (${poly(sub.den)})${delay}`;
  }
  if (!sub.gain) return 'no path (0)';
  const delay = isNum(sub.delay) && sub.delay !== 0 ? `, dead time ${fmt(sub.delay)} ${timeUnit}` : '';
  return `K ${fmt(sub.gain)}, τ ${fmt(sub.tau ?? 0)} ${timeUnit}${delay}`;
}

/**
 * The model a reference names (a preset or stored plant) or the inline model itself.
 * @param {string | import('./types.js').Model} ref @returns {Promise<import('./types.js').Model>}
 */
export async function resolveModel(ref) {
  if (ref && typeof ref === 'object') return ref;
  const known = state.plants.find((p) => p.name === ref);
  if (known) return known.model;
  const plant = await api(`/plants/${encodeURIComponent(String(ref))}`);
  return plant.model;
}

/** The true plant of a simulation request, as the service builds it: the plant, with each
 * mismatched submodel replaced by the model's submodel perturbed (gain ×, every time constant
 * ×, dead time +). Mirrors `Submodel::perturbed`.
 * @param {import('./types.js').Model} plant @param {import('./types.js').Model} model
 * @param {{ submodel: string, gain?: number, tau?: number, delay?: number }[] | undefined} mismatches
 * @returns {import('./types.js').Model}
 */
export function truePlant(plant, model, mismatches) {
  const result = clone(plant);
  for (const mm of mismatches || []) {
    const ij = parseSubName(mm.submodel);
    if (!ij) throw new Error(`cannot read the submodel name ${mm.submodel}`);
    const [i, j] = ij;
    const sub = clone(model.submodels[i][j]);
    const g = mm.gain ?? 1, f = mm.tau ?? 1, d = mm.delay ?? 0;
    if (sub.num || sub.den) {
      const scaled = (c) => c.map((x, k) => x * f ** (c.length - 1 - k));
      sub.num = scaled(sub.num).map((x) => x * g);
      sub.den = scaled(sub.den);
      sub.delay = (sub.delay ?? 0) + d;
    } else if (sub.gain) {
      sub.gain *= g;
      sub.tau = (sub.tau ?? 0) * f;
      sub.delay = (sub.delay ?? 0) + d;
    }
    result.submodels[i][j] = sub;
  }
  return result;
}

/**
 * A simulation request's mismatches in words: "G11 gain ×0.7692; G22 dead time +2".
 * @param {{ mismatches?: { submodel: string, gain?: number, tau?: number, delay?: number }[] } | null | undefined} request
 */
export function describeMismatches(request) {
  const list = request?.mismatches || [];
  if (!list.length) return 'no mismatch injected';
  return list.map((mm) => [
    mm.submodel,
    mm.gain !== undefined && mm.gain !== 1 ? `gain ×${fmt(mm.gain)}` : null,
    mm.tau !== undefined && mm.tau !== 1 ? `τ ×${fmt(mm.tau)}` : null,
    mm.delay ? `dead time +${fmt(mm.delay)}` : null,
  ].filter(Boolean).join(' ')).join('; ');
}
