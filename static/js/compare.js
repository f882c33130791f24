// @ts-check
// The model under test against its extension, as the report's `comparison` and
// `step_responses` give them: each output measured against both predictions with the fit on the
// held-out samples and the estimation samples shaded, and each submodel's unit-step response.
// The numbers are the report's; this module only draws them (uPlot, vendored, as `uPlot`).

import { $, el } from './dom.js';
import { fmt, isNum } from './format.js';
import { inputName, outputName, parseSubName, withUnit } from './models.js';

/** @typedef {import('./types.js').Model} Model */
/** @typedef {import('./types.js').Units} Units */
/** @typedef {import('./types.js').Report} Report */

const MEASURED = '#1b1f24';
const GIVEN = '#E69F00';
const EXTENDED = '#0072B2';
const SHADE = 'rgba(85, 93, 102, 0.13)';

/** @type {any[]} */
let plots = [];

/** A fit in percent to two decimals: near 100 %, rounding to fewer would hide the difference. */
const fitText = (/** @type {number | null | undefined} */ x) => (isNum(x) ? `${x.toFixed(2).replace('-', '−')} %` : '—');

const widthIn = (/** @type {HTMLElement} */ container) => Math.max(260, container.clientWidth - 4);

/** @param {any} plot @param {number} from @param {number} to */
function shade(plot, from, to) {
  const { ctx, bbox } = plot;
  const x0 = Math.max(bbox.left, plot.valToPos(from, 'x', true));
  const x1 = Math.min(bbox.left + bbox.width, plot.valToPos(to, 'x', true));
  if (!(x1 > x0)) return;
  ctx.save();
  ctx.fillStyle = SHADE;
  ctx.fillRect(x0, bbox.top, x1 - x0, bbox.height);
  ctx.restore();
}

/**
 * uPlot options for one chart of lines over a shared x.
 * @param {{ unit: string, xLabel: string, width: number, height: number,
 *   lines: { label: string, stroke: string, dash?: number[] }[], shadeTo?: number, yRange?: [number, number] }} chart
 */
function options(chart) {
  return {
    width: chart.width,
    height: chart.height,
    scales: { x: { time: false }, ...(chart.yRange ? { y: { range: chart.yRange } } : {}) },
    axes: [{ label: chart.xLabel, size: 38 }, { label: chart.unit, size: 64 }],
    legend: { live: true },
    cursor: { drag: { x: true, y: false, setScale: true } },
    series: [{ label: chart.xLabel, value: (/** @type {any} */ _, /** @type {number} */ v) => fmt(v, 5) },
      ...chart.lines.map((line) => ({ label: line.label, stroke: line.stroke, dash: line.dash, width: 1.4, spanGaps: false,
        value: (/** @type {any} */ _, /** @type {number} */ v) => fmt(v, 4) }))],
    hooks: isNum(chart.shadeTo) ? { drawClear: [(/** @type {any} */ plot) => shade(plot, plot.scales.x.min, chart.shadeTo)] } : {},
  };
}

/**
 * The range of `values` with a margin, or undefined when none is a number.
 * @param {(number | null)[]} values @returns {[number, number] | undefined}
 */
function spanOf(values) {
  let [lo, hi] = [Infinity, -Infinity];
  for (const v of values) {
    if (!isNum(v)) continue;
    lo = Math.min(lo, v);
    hi = Math.max(hi, v);
  }
  if (!(hi >= lo)) return undefined;
  const pad = (hi - lo) * 0.08 || Math.abs(hi) * 0.1 || 1;
  return [lo - pad, hi + pad];
}

function destroyPlots() {
  plots.forEach((plot) => plot.destroy());
  plots = [];
}

/**
 * The measured outputs against the given and the extended model's predictions.
 * @param {HTMLElement} container @param {Model} model @param {Report} report @param {Units} u
 */
export function renderComparison(container, model, report, u) {
  destroyPlots();
  const comparison = report.comparison;
  if (!comparison) {
    container.replaceChildren(el('p', { class: 'hint', text: 'The report has no prediction comparison (analysed before the service made one).' }));
    return;
  }
  if (typeof uPlot !== 'function') throw new Error('the plotting library (static/vendor/uplot) did not load');
  const [start, end] = comparison.held_out;
  const time = comparison.samples.map((k) => k * model.ts);
  const fits = el('table', { class: 'data', dataset: { table: 'fit' } },
    el('caption', { text: `Fit on the held-out samples ${start}–${end - 1}: 100 · (1 − ‖y − ŷ‖ / ‖y − mean y‖); 100 % is exact, 0 % no better than the mean` }),
    el('thead', {}, el('tr', {}, ['Output', 'given model', 'extended model', 'change'].map((h) => el('th', { scope: 'col', text: h })))),
    el('tbody', {}, comparison.outputs.map((o) => {
      const change = isNum(o.fit_model_pct) && isNum(o.fit_extended_pct) ? o.fit_extended_pct - o.fit_model_pct : null;
      return el('tr', { dataset: { output: o.output } },
        el('th', { scope: 'row', text: outputName(model, o.output - 1) }),
        el('td', { text: fitText(o.fit_model_pct) }), el('td', { text: fitText(o.fit_extended_pct) }),
        el('td', { class: isNum(change) && change < 0 ? 'worse' : '', text: !isNum(change) ? '—'
          : `${change >= 0 ? '+' : '−'}${fmt(Math.abs(change), 3)} points${change < 0 ? ' ⚠ worse' : ''}` }));
    })));
  const note = el('p', { class: 'hint' }, el('span', { class: 'swatch', 'aria-hidden': 'true' }),
    ` Shaded: samples 0–${start - 1}, which estimated the extension compared here; the fit is judged on the rest. Values are deviations from the operating point.`);
  container.replaceChildren(fits, note);
  const width = widthIn(container);
  const xLabel = `time (${u.time})`;
  for (const o of comparison.outputs) {
    const i = o.output - 1;
    const name = outputName(model, i);
    // The scale follows the measurement (and the extension, which should track it): a model
    // far off would otherwise flatten both into a line. What leaves the scale is said.
    const yRange = spanOf([...o.measured, ...o.extended]);
    const offScale = yRange && o.model.some((v) => isNum(v) && (v < yRange[0] || v > yRange[1]));
    const box = el('div', { class: 'series-plot plot', dataset: { plot: 'comparison', output: o.output } },
      el('h4', { text: `${withUnit(name, u.output(i))}: measured, given model (fit ${fitText(o.fit_model_pct)}), extended model (fit ${fitText(o.fit_extended_pct)})${offScale ? '; the given model\'s prediction runs off the scale' : ''}` }));
    container.append(box);
    const chart = {
      unit: u.output(i), xLabel, width, height: 200, shadeTo: start * model.ts, yRange,
      lines: [{ label: `measured ${name}`, stroke: MEASURED }, { label: 'given model', stroke: GIVEN, dash: [5, 3] },
        { label: 'extended model', stroke: EXTENDED }],
    };
    plots.push(new uPlot(options(chart), [time, o.measured, o.model, o.extended], box));
  }
}

/**
 * Each submodel's unit-step response, given against extended; the grid's cells link here.
 * @param {HTMLElement} container @param {Model} model @param {Report} report @param {Units} u
 */
export function renderStepResponses(container, model, report, u) {
  const steps = report.step_responses;
  if (!steps?.length) {
    container.replaceChildren(el('p', { class: 'hint', text: 'The report has no step responses (analysed before the service made them).' }));
    return;
  }
  if (typeof uPlot !== 'function') throw new Error('the plotting library (static/vendor/uplot) did not load');
  const changed = new Set((report.findings || []).map((f) => f.submodel));
  container.replaceChildren();
  for (const step of steps) {
    const ij = parseSubName(step.submodel);
    const [i, j] = ij || [0, 0];
    const unit = u.output(i) && u.input(j) ? `${u.output(i)} per ${u.input(j)}` : '';
    const box = el('figure', {
      class: `plot step-plot${changed.has(step.submodel) ? ' flagged' : ''}`, id: stepId(step.submodel), tabindex: '-1',
      dataset: { plot: 'step', submodel: step.submodel },
    }, el('h4', { text: `${step.submodel}: ${outputName(model, i)} ← ${inputName(model, j)}${changed.has(step.submodel) ? ' (extended)' : ' (unchanged)'}` }));
    container.append(box);
    const chart = {
      unit, xLabel: `time since the unit step (${u.time})`, width: stepWidth(box), height: 180,
      lines: [{ label: 'given model', stroke: GIVEN, dash: [5, 3] }, { label: 'extended model', stroke: EXTENDED }],
    };
    plots.push(new uPlot(options(chart), [step.time, step.model, step.extended], box));
  }
}

/** The id of a submodel's step-response figure. */
export const stepId = (/** @type {string} */ submodel) => `step-${submodel}`;

/**
 * A link from a grid cell to its step response, which keeps the page's `#analysis=` address.
 * @param {string} submodel
 */
export function stepLink(submodel) {
  return el('a', {
    href: `#${stepId(submodel)}`, class: 'small step-link', dataset: { stepLink: submodel },
    onclick: (/** @type {MouseEvent} */ e) => {
      const figure = document.getElementById(stepId(submodel));
      if (!figure) return;
      e.preventDefault();
      figure.scrollIntoView({ block: 'center' });
      figure.focus({ preventScroll: true });
    },
  }, `step response of ${submodel}`);
}

/** A step plot fills its cell of the grid, whose width the style sheet decides. */
const stepWidth = (/** @type {HTMLElement} */ figure) => Math.max(200, figure.clientWidth - 10);

export function resizeComparison() {
  const box = $('#res-comparison');
  if (!box) return;
  const width = widthIn(box);
  for (const plot of plots) {
    const figure = plot.root.closest('[data-plot="step"]');
    const target = figure ? stepWidth(figure) : width;
    if (Math.abs(plot.width - target) > 2) plot.setSize({ width: target, height: plot.height });
  }
}
