// @ts-check
// Two parts of the results that say what the data hold besides model error: the closed loop
// run again with the extended model (tracking before and after, each loop's stability margin,
// on the simulated plant or on the extended model as the plant's estimate), and the noise and
// unmeasured load the structured method found in each output (its noise model, the load steps
// it left out and the level each step moved).

import { $, el } from './dom.js';
import { fmt, fmtPct, isNum } from './format.js';
import { outputName, withUnit } from './models.js';

/** @param {import('./types.js').Model} model @param {import('./types.js').Report} report @param {import('./types.js').Units} u */
export function renderClosedLoop(model, report, u) {
  const container = $('#res-closed-loop');
  const loop = report.improvement?.closed_loop;
  if (!loop) {
    container.replaceChildren(el('p', { class: 'hint', text: 'No closed-loop comparison: the loop is run again with the extended model only when a submodel was flagged.' }));
    return;
  }
  const estimate = loop.plant === 'estimate';
  const plantWords = estimate
    ? 'the extended model as the plant’s estimate (the data were not simulated here), on the default experiment: what deploying the extended model should gain'
    : 'the simulated plant, with the run’s own setpoints and noise';
  const change = (pct) => (!isNum(pct) ? '—' : Math.abs(pct) < 0.005 ? 'unchanged'
    : pct > 0 ? `${fmtPct(pct)} less` : `${fmtPct(-pct)} more`);
  const squared = (i) => (u.output(i) ? ` (${u.output(i)})²` : '');
  const tracking = el('table', { class: 'data', dataset: { table: 'tracking', plant: loop.plant || 'simulated' } },
    el('caption', { text: `Tracking error over the whole run on ${plantWords}: ISE = Σ (r − y)², IAE = Σ |r − y|; before: the given model in the controller, after: the extended one. ▲ marks an output tracked worse after.` }),
    el('thead', {}, el('tr', {}, ['Output', 'ISE before', 'ISE after', 'ISE change', 'IAE before', 'IAE after'].map((h) => el('th', { scope: 'col', text: h })))),
    el('tbody', {}, (loop.outputs || []).map((o) => {
      const i = o.output - 1;
      return el('tr', { dataset: { output: o.output, worse: String(Boolean(o.worse)) }, class: o.worse ? 'worse' : null },
        el('th', { scope: 'row', text: withUnit(outputName(model, i), u.output(i)) }),
        el('td', { text: `${fmt(o.ise_before, 3)}${squared(i)}` }), el('td', { text: `${fmt(o.ise_after, 3)}${squared(i)}` }),
        el('td', { text: `${change(o.ise_reduction_pct)}${o.worse ? ' ▲ worse' : ''}` }),
        el('td', { text: fmt(o.iae_before, 3) }), el('td', { text: fmt(o.iae_after, 3) }));
    })));
  const distances = loop.submodels?.length ? el('table', { class: 'data', dataset: { table: 'distances' } },
    el('caption', { text: 'Distance of each flagged submodel’s unit-step response from the true plant’s (relative 2-norm; 0 is exact)' }),
    el('thead', {}, el('tr', {}, ['Submodel', 'given model', 'extended model'].map((h) => el('th', { scope: 'col', text: h })))),
    el('tbody', {}, loop.submodels.map((d) => el('tr', { dataset: { submodel: d.submodel } },
      el('th', { scope: 'row', text: d.submodel }), el('td', { text: fmt(d.model, 3) }), el('td', { text: fmt(d.estimate, 3) }))))) : null;
  container.replaceChildren(tracking, distances, stabilityTable(loop.stability, estimate));
}

/** @param {any} stability the report's StabilityDto @param {boolean} estimate */
function stabilityTable(stability, estimate) {
  if (!stability) return null;
  const verdict = (stable) => (stable === true ? '✓ stable' : stable === false ? '⚠ unstable' : 'not computed');
  const row = (label, radius, stable, key) => el('tr', { dataset: { loop: key, stable: String(stable) } },
    el('th', { scope: 'row', text: label }), el('td', { text: fmt(radius, 4) }), el('td', { text: verdict(stable) }));
  return el('table', { class: 'data', dataset: { table: 'stability' } },
    el('caption', { text: `Stability margin of the unconstrained MPC loop on ${estimate ? 'the plant the data describe (the extended model)' : 'the simulated plant'}: the spectral radius of the loop’s state matrix, stable below 1` }),
    el('thead', {}, el('tr', {}, ['Controller model', 'spectral radius', ''].map((h) => el('th', { scope: 'col', text: h })))),
    el('tbody', {},
      row('the given model (today’s controller)', stability.spectral_radius_before, stability.stable_before, 'before'),
      row('the extended model', stability.spectral_radius_after, stability.stable_after, 'after')));
}

/** @param {import('./types.js').Model} model @param {import('./types.js').Report} report @param {import('./types.js').Units} u */
export function renderDisturbances(model, report, u) {
  const container = $('#res-disturbances');
  const describe = (m) => (m.differenced ? 'differenced ' : '') + (m.order === 0 && !m.differenced ? 'white'
    : `AR(${m.order})${m.moving_average ? `, moving average ${fmt(m.moving_average, 2)}` : ''}`);
  const noise = el('table', { class: 'data', dataset: { table: 'noise-models' } },
    el('caption', { text: 'The noise model of each output that the structured fits and tests whiten with (chosen by BIC)' }),
    el('thead', {}, el('tr', {}, ['Output', 'noise model', 'innovation σ'].map((h) => el('th', { scope: 'col', text: h })))),
    el('tbody', {}, (report.noise_models || []).map((m) => el('tr', { dataset: { output: m.output } },
      el('th', { scope: 'row', text: withUnit(outputName(model, m.output - 1), u.output(m.output - 1)) }),
      el('td', { text: describe(m) }),
      el('td', { text: isNum(m.innovation_variance) ? fmt(Math.sqrt(m.innovation_variance), 3) : '—' })))));
  const steps = report.load_steps || [];
  const p = (report.noise_models || []).length;
  const stepsTable = steps.length ? el('table', { class: 'data', dataset: { table: 'load-steps' } },
    el('caption', { text: 'Steps of an unmeasured load: each transient is left out of the fits and tests like a gap, and each output’s level after it is estimated with its row’s submodels' }),
    el('thead', {}, el('tr', {}, el('th', { scope: 'col', text: 'samples left out' }),
      Array.from({ length: p }, (_, i) => el('th', { scope: 'col', text: `level change of ${withUnit(outputName(model, i), u.output(i))}` })))),
    el('tbody', {}, steps.map((s) => el('tr', { dataset: { start: s.samples[0] } },
      el('th', { scope: 'row', text: `${s.samples[0]}–${s.samples[1] - 1}` }),
      Array.from({ length: p }, (_, i) => el('td', { text: fmt(s.level_change?.[i], 3) })))))) : null;
  container.replaceChildren(noise, stepsTable || el('p', { class: 'hint', dataset: { loadSteps: 'none' }, text: 'No steps of an unmeasured load were found.' }));
}
