// @ts-check
// Reading the analysis report: where its parts are, whatever the shape the service's version
// gives them (the page reads older and newer reports alike).

import { isNum } from './format.js';
import { subName } from './models.js';

/** The structured method's per-submodel tests. @param {import('./types.js').Report} report @returns {any[]} */
export function submodelTests(report) {
  return report.submodels || report.tests || [];
}

/** A gain or τ factor of a perturbation or standard error. */
/** @type {(p: any, key: string) => number | undefined} */
export const factor = (p, key) => p?.[`${key}_factor`] ?? p?.[key];
/** @type {(p: any) => number | undefined} */
export const addedDelay = (p) => p?.added_delay ?? p?.delay;

/** The mismatch a simulation injected into submodel `name`, if any. @param {import('./types.js').Job | null} sim @param {string} name */
export function injectedFor(sim, name) {
  return (sim?.request?.mismatches || []).find((mm) => mm.submodel === name) || null;
}

/**
 * The report's `paper` part as a list of blocks, one per decorrelation structure, whatever
 * the nesting: `{arx, fir}`, a list, or one result.
 * @param {any} paper @returns {{ label: string, error?: string, submodels: any[], models: any[], flagged: string[] }[]}
 */
export function paperBlocks(paper) {
  if (!paper) return [];
  let raw;
  if (Array.isArray(paper)) raw = paper.map((d) => [structureLabel(d), d]);
  else if (paper.arx || paper.fir || paper.ARX || paper.FIR) {
    raw = Object.entries(paper).filter(([, d]) => d && typeof d === 'object' && !Array.isArray(d)).map(([k, d]) => [k.toUpperCase(), d]);
  } else if (Array.isArray(paper.results)) raw = paper.results.map((d) => [structureLabel(d), d]);
  else raw = [[structureLabel(paper), paper]];
  // `{structure, result, error}`: a run that could not be made carries its reason instead.
  return raw.map(([label, data]) => {
    if ('result' in data || 'error' in data) {
      if (!data.result) return { label, error: data.error || 'no result and no reason given', submodels: [], models: [], flagged: [] };
      return normalisePaper(label, data.result);
    }
    return normalisePaper(label, data);
  });
}

function structureLabel(d) {
  const s = d.structure ?? d.settings?.structure ?? d.decorrelation ?? d.method;
  return s ? String(s).toUpperCase() : 'paper';
}

function normalisePaper(label, d) {
  const list = (d.submodels || d.correlations || d.cross_correlations || []).flat();
  const submodels = list.map((s) => {
    const c = s.correlation || s.crosscorr || s.ccf || s;
    const limit = s.limit ?? c.limit;
    const [lo, hi] = Array.isArray(s.limits) ? s.limits
      : [s.lower_limit ?? s.lower ?? (isNum(limit) ? -limit : null), s.upper_limit ?? s.upper ?? limit];
    const values = (c.values || c.r || c.corr || []).map((v) => (isNum(v) ? v : null));
    const lags = c.lags || values.map((_, k) => k - Math.floor(values.length / 2));
    const name = s.submodel || s.name || (isNum(s.output) && isNum(s.input) ? subName(s.output - 1, s.input - 1) : '?');
    const maxAbs = s.max_abs ?? s.max_abs_corr ?? (values.length ? Math.max(...values.filter(isNum).map(Math.abs)) : null);
    return { name, lags, values, limitLow: lo, limitHigh: hi, maxAbs, lagOfMax: s.lag_of_max, flagged: Boolean(s.flagged), status: s.status };
  });
  const models = (d.models || d.decorrelation_models || []).map((mdl) => {
    const sweep = mdl.sweep || mdl;
    const rows = sweep.rows || sweep.table || mdl.ppe || [];
    let chosen = sweep.chosen ?? mdl.chosen;
    if (!isNum(chosen)) chosen = rows.findIndex((r) => r.chosen);
    const params = mdl.parameters || mdl.chosen_model || sweep.chosen_model || (mdl.a || mdl.b ? { a: mdl.a, b: mdl.b } : null);
    return { name: mdl.name || mdl.target || '?', target: mdl.target, regressors: mdl.regressors || [], nk: mdl.nk, rows, chosen, params, role: mdl.role };
  });
  return { label, submodels, models, flagged: d.flagged || submodels.filter((s) => s.flagged).map((s) => s.name), raw: d };
}
