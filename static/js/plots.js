// @ts-check
// Every plot of the page: the time series with uPlot (vendored, loaded as a classic script
// before the modules, so `uPlot` is a global), the cross-correlation stems and the improvement
// bars in SVG. The uPlot instances live here, with the zoom that keeps them on one time axis.

import { $, el, svgEl } from './dom.js';
import { fmt, fmtPct, isNum } from './format.js';
import { inputName, outputName, parseSubName, withUnit } from './models.js';
import { merged } from './thin.js';

// Okabe–Ito colours: distinguishable with the common colour-vision deficiencies.
const COLOURS = ['#0072B2', '#E69F00', '#009E73', '#CC79A7', '#D55E00', '#56B4E9', '#000000', '#F0E442'];

let seriesPlots = [];
let preparationPlots = [];
let previewPlots = [];
let zoomSyncing = false;

/** Points per channel a time-series chart is sent: two per pixel column of a wide screen. */
export const CHART_POINTS = 4000;

/** The width a plot takes in `container`. */
const widthIn = (container) => Math.max(280, container.clientWidth - 4);

// uPlot options for one chart of time series; `syncKey` links the cursors of a group.
/** @param {{ unit: string, lines: any[] }} chart @param {number} width @param {string} timeLabel @param {string | null} syncKey @param {number} [height] */
function seriesOptions(chart, width, timeLabel, syncKey, height = 210) {
  return {
    width,
    height,
    scales: { x: { time: false } },
    axes: [{ label: timeLabel, size: 38 }, { label: chart.unit, size: 64 }],
    legend: { live: true },
    cursor: { ...(syncKey ? { sync: { key: syncKey } } : {}), drag: { x: true, y: false, setScale: true } },
    series: [{ label: 'time', value: (_, v) => fmt(v, 5) }, ...chart.lines.map((line) => ({
      label: line.label, stroke: line.stroke, width: 1.4, dash: line.dash,
      paths: line.stepped ? uPlot.paths.stepped({ align: 1 }) : undefined,
      value: (_, v) => fmt(v, 4),
    }))],
  };
}

/**
 * A chart of `lines`, each picking its column from a DatasetPlot, over the record of `source`
 * (api.js `plotSource`): the whole record at the chart's resolution, and each window the time
 * axis is zoomed to fetched at that resolution again. `onZoom` hears the chart whose time axis
 * moved.
 * @param {any} options uPlot's @param {import('./types.js').PlotSource} source
 * @param {{ pick: (plot: any) => (number | null)[] }[]} lines @param {HTMLElement} box @param {(plot: any) => void} [onZoom]
 */
function thinnedChart(options, source, lines, box, onZoom) {
  const columns = (/** @type {any} */ plot) => [plot.time, ...lines.map((line) => line.pick(plot))];
  const whole = columns(source.overview);
  let asked = '';
  options.hooks = { setScale: [(/** @type {any} */ plot, /** @type {string} */ key) => {
    if (key !== 'x') return;
    onZoom?.(plot);
    const { min, max } = plot.scales.x;
    const mine = asked = `${min} ${max}`;
    source.window(min, max).then((part) => {
      // A later zoom has asked for another window, or the chart was replaced.
      if (asked !== mine || !plot.root.isConnected) return;
      // Chart data only: the scales stay where the zoom put them.
      plot.setData(part ? merged(whole, columns(part)) : whole, false);
      plot.redraw();
    }).catch(() => {
      // The coarser view stays; the next zoom asks again.
    });
  }] };
  return new uPlot(options, whole, box);
}

const setpointLine = (/** @type {number} */ i) => ({ label: `setpoint r${i + 1}`, pick: (/** @type {any} */ p) => p.r[i], stroke: '#555d66', dash: [6, 4], stepped: true });
const inputLines = (/** @type {import('./types.js').Model} */ model, /** @type {any} */ plot) => plot.u.map((/** @type {any} */ _, /** @type {number} */ j) => ({ label: inputName(model, j), pick: (/** @type {any} */ p) => p.u[j], stroke: COLOURS[(j + 2) % COLOURS.length], stepped: true }));
const measuredLine = (/** @type {import('./types.js').Model} */ model, /** @type {number} */ i) => ({ label: `measured ${outputName(model, i)}`, pick: (/** @type {any} */ p) => p.y[i], stroke: COLOURS[0] });

/**
 * The uploaded data as recorded, before the analysis: one chart per output, one of the inputs.
 * @param {HTMLElement} container @param {import('./types.js').Model} model
 * @param {import('./types.js').PlotSource} source api.js `plotSource`
 * @param {import('./types.js').Units} u @param {string} timeLabel
 */
export function drawPreparation(container, model, source, u, timeLabel) {
  preparationPlots.forEach((plot) => plot.destroy());
  preparationPlots = [];
  container.replaceChildren();
  if (typeof uPlot !== 'function') return;
  const overview = source.overview;
  const charts = overview.y.map((/** @type {any} */ _, /** @type {number} */ i) => ({
    title: `${outputName(model, i)} as recorded`, unit: u.output(i),
    lines: [setpointLine(i), measuredLine(model, i)],
  }));
  charts.push({ title: 'Inputs as recorded', unit: u.input(0), lines: inputLines(model, overview) });
  const width = widthIn(container);
  for (const chart of charts) {
    const plotBox = el('div', { class: 'series-plot plot', dataset: { plot: 'preparation' } }, el('h4', { text: chart.title }));
    container.append(plotBox);
    preparationPlots.push(thinnedChart(seriesOptions(chart, width, timeLabel, null), source, chart.lines, plotBox));
  }
}

/** One unit for a chart of several channels, or none when they differ. @param {number} n @param {(k: number) => string} unitOf */
const sharedUnit = (n, unitOf) => (new Set(Array.from({ length: n }, (_, k) => unitOf(k))).size === 1 ? unitOf(0) : '');

/**
 * The data just chosen, small: one chart of the outputs, one of the inputs, from the
 * service's thinned preview.
 * @param {HTMLElement} container @param {import('./types.js').Model} model
 * @param {{ time: number[], u: (number | null)[][], y: (number | null)[][] }} plot the DatasetPreview's plot
 * @param {import('./types.js').Units} u @param {string} timeLabel
 */
export function drawPreview(container, model, plot, u, timeLabel) {
  previewPlots.forEach((chart) => chart.destroy());
  previewPlots = [];
  container.replaceChildren();
  if (typeof uPlot !== 'function') throw new Error('the plotting library (static/vendor/uplot) did not load');
  const charts = [
    { title: 'Outputs', unit: sharedUnit(plot.y.length, u.output),
      lines: plot.y.map((data, i) => ({ label: withUnit(outputName(model, i), u.output(i)), data, stroke: COLOURS[i % COLOURS.length] })) },
    { title: 'Inputs', unit: sharedUnit(plot.u.length, u.input),
      lines: plot.u.map((data, j) => ({ label: withUnit(inputName(model, j), u.input(j)), data, stroke: COLOURS[(j + 2) % COLOURS.length], stepped: true })) },
  ];
  for (const chart of charts) {
    const box = el('div', { class: 'series-plot plot', dataset: { plot: 'preview' } }, el('h4', { text: chart.title }));
    container.append(box);
    previewPlots.push(new uPlot(seriesOptions(chart, previewWidth(box), timeLabel, null, 150), [plot.time, ...chart.lines.map((l) => l.data)], box));
  }
}

/** A preview chart fills its cell of the grid, whose width the style sheet decides, inside its padding. */
const previewWidth = (/** @type {HTMLElement} */ box) => Math.max(200, box.clientWidth - 12);

/**
 * The analysed run: outputs with setpoints and model predictions, inputs, residuals; the
 * charts share the cursor and the zoom.
 * @param {HTMLElement} container @param {import('./types.js').Model} model
 * @param {import('./types.js').PlotSource} source api.js `plotSource`
 * @param {import('./types.js').Units} u
 */
export function drawSeries(container, model, source, u) {
  for (const plot of seriesPlots) plot.destroy();
  seriesPlots = [];
  container.replaceChildren();
  if (typeof uPlot !== 'function') throw new Error('the plotting library (static/vendor/uplot) did not load');
  const overview = source.overview;
  const p = overview.y.length, m = overview.u.length;
  const hasYm = Boolean(overview.ym);
  const charts = [];
  for (let i = 0; i < p; i++) {
    /** @type {any[]} */
    const lines = [setpointLine(i), measuredLine(model, i)];
    if (hasYm) lines.push({ label: `model prediction ym${i + 1}`, pick: (/** @type {any} */ q) => q.ym[i], stroke: COLOURS[1], dash: [2, 2] });
    charts.push({ title: `Output ${outputName(model, i)}: setpoint, measurement and model prediction`, unit: u.output(i), lines });
  }
  charts.push({
    title: 'Inputs (controller moves)', unit: m === 1 || new Set(Array.from({ length: m }, (_, j) => u.input(j))).size === 1 ? u.input(0) : '',
    lines: inputLines(model, overview),
  });
  if (hasYm) {
    charts.push({
      title: 'Residuals y − ym (what the model does not explain)', unit: p === 1 || new Set(Array.from({ length: p }, (_, i) => u.output(i))).size === 1 ? u.output(0) : '',
      lines: Array.from({ length: p }, (_, i) => ({ label: `e${i + 1} (${outputName(model, i)})`, pick: (/** @type {any} */ q) => q.residual[i], stroke: COLOURS[(i + 4) % COLOURS.length] })),
    });
  } else {
    container.append(el('p', { class: 'hint', text: 'These data carry no model predictions: the analysis computed them from the model and the inputs; residual plots need them stored with the data.' }));
  }
  const width = widthIn(container);
  for (const chart of charts) {
    const box = el('div', { class: 'series-plot plot', dataset: { plot: 'series' } }, el('h4', { text: chart.title }));
    container.append(box);
    const options = seriesOptions(chart, width, model.ts === 1 ? `time (${u.time})` : 'time or sample index', 'mpmscope-series');
    seriesPlots.push(thinnedChart(options, source, chart.lines, box, syncZoom));
  }
}

/** @param {any} source the uPlot instance whose time axis moved */
function syncZoom(source) {
  if (zoomSyncing) return;
  zoomSyncing = true;
  const { min, max } = source.scales.x;
  for (const plot of seriesPlots) if (plot !== source) plot.setScale('x', { min, max });
  zoomSyncing = false;
  // The shown time window, for people reading the page source and for the browser test.
  Object.assign($('#res-series').dataset, { xMin: fmt(min, 6), xMax: fmt(max, 6) });
}

/**
 * The keyboard's zoom: `in`, `out`, `left`, `right` or back to the whole run.
 * @param {'in' | 'out' | 'left' | 'right' | 'reset' | string} action
 */
export function zoomSeries(action) {
  const plot = seriesPlots[0];
  if (!plot) return;
  const t = plot.data[0];
  const full = [t[0], t[t.length - 1]];
  let { min, max } = plot.scales.x;
  const span = max - min;
  if (action === 'in') [min, max] = [min + span / 4, max - span / 4];
  else if (action === 'out') [min, max] = [min - span / 2, max + span / 2];
  else if (action === 'left') [min, max] = [min - span / 3, max - span / 3];
  else if (action === 'right') [min, max] = [min + span / 3, max + span / 3];
  else [min, max] = full;
  const width = Math.min(max - min, full[1] - full[0]);
  min = Math.max(full[0], Math.min(min, full[1] - width));
  max = min + width;
  plot.setScale('x', { min, max });
}

/** The preview's charts follow the width of their box, as the time series do. */
export function resizePreview() {
  for (const plot of previewPlots) {
    const width = previewWidth(plot.root.parentElement);
    if (Math.abs(plot.width - width) > 2) plot.setSize({ width, height: plot.height });
  }
}

export function resizeSeries() {
  const width = widthIn($('#res-series'));
  for (const plot of seriesPlots) if (Math.abs(plot.width - width) > 2) plot.setSize({ width, height: plot.height });
}

/**
 * Held-out residual variance before and after the extension, per output, as bars relative
 * to "before".
 * @param {import('./types.js').Model} model @param {any[]} outputs the report's improvement.outputs @param {import('./types.js').Units} u @returns {SVGSVGElement}
 */
export function improvementChart(model, outputs, u) {
  const W = 520, rowH = 62, left = 96, right = 150, top = 22;
  const H = top + outputs.length * rowH + 26;
  const plotW = W - left - right;
  const svg = svgEl('svg', { viewBox: `0 0 ${W} ${H}`, role: 'img', 'aria-labelledby': 'improvement-title' });
  svg.append(svgEl('title', { id: 'improvement-title' }, 'Held-out residual variance before and after the extension, per output, relative to before'));
  svg.append(svgEl('text', { x: left, y: 14, 'font-size': 11, fill: '#555d66' }, 'residual variance on held-out samples, % of before'));
  for (const [k, o] of outputs.entries()) {
    const i = (o.output ?? k + 1) - 1;
    const y0 = top + k * rowH;
    const before = o.residual_variance_before, after = o.residual_variance_after;
    const ratio = isNum(before) && before > 0 && isNum(after) ? after / before : null;
    svg.append(svgEl('text', { x: left - 8, y: y0 + 26, 'text-anchor': 'end', 'font-size': 12, 'font-weight': 600 }, outputName(model, i)));
    // Widths relative to "before" (two thirds of the plot, so that a worse "after" fits).
    const bar = (y, frac, colour, label, text, faded) => {
      const w = Math.max(1.5, plotW * (2 / 3) * Math.min(frac ?? 0, 1.5));
      svg.append(svgEl('rect', { x: left, y, width: w, height: 18, fill: colour, stroke: '#1b1f24', 'stroke-width': 0.6, 'fill-opacity': faded ? 0.55 : 1 }));
      svg.append(svgEl('text', { x: Math.min(left + w + 5, W - right + 4), y: y + 13, 'font-size': 11 }, `${label}: ${text}`));
    };
    const varUnit = u.output(i) ? ` (${u.output(i)})²` : '';
    const change = !isNum(o.reduction_pct) ? ''
      : Math.abs(o.reduction_pct) < 0.005 ? ', unchanged'
        : o.reduction_pct > 0 ? `, ${fmtPct(o.reduction_pct)} less` : `, ${fmtPct(-o.reduction_pct)} more`;
    bar(y0 + 4, 1, '#8a949e', 'before', `${fmt(before, 3)}${varUnit}`, true);
    // An output whose extension the samples before the held-out part could not estimate has
    // nothing measured after it (the report lists it in improvement.unestimated_outputs).
    const afterText = isNum(after) ? `${fmt(after, 3)}${varUnit}${change}` : 'not measured: too few samples to estimate';
    bar(y0 + 26, ratio, '#0072B2', 'after', afterText);
    if (isNum(o.ppe_before)) {
      svg.append(svgEl('text', { x: left, y: y0 + 58, 'font-size': 10.5, fill: '#555d66' }, `PPE ${fmt(o.ppe_before, 3)} % → ${fmt(o.ppe_after, 3)} %`));
    }
  }
  // The "before" bar spans two thirds of the width: "after" may be worse and needs room.
  const x100 = left + plotW * (2 / 3);
  svg.append(svgEl('line', { x1: x100, x2: x100, y1: top - 4, y2: H - 16, stroke: '#555d66', 'stroke-dasharray': '3 3' }));
  svg.append(svgEl('text', { x: x100, y: H - 4, 'text-anchor': 'middle', 'font-size': 10.5, fill: '#555d66' }, '100 % (before)'));
  return svg;
}

/**
 * One submodel's cross-correlation over the lags with its limits (the paper's Figs. 3–5).
 * @param {import('./types.js').Model} model @param {any} s one submodel's correlation, as paperBlocks gives it @returns {HTMLElement}
 */
export function stemPlot(model, s) {
  const W = 340, H = 190, L = 52, R = 8, T = 10, B = 30;
  const values = s.values || [];
  const lags = s.lags || [];
  const hi = isNum(s.limitHigh) ? s.limitHigh : null;
  const lo = isNum(s.limitLow) ? s.limitLow : (hi !== null ? -hi : null);
  const span = Math.max(...values.filter(isNum).map(Math.abs), Math.abs(hi ?? 0), Math.abs(lo ?? 0), 1e-9) * 1.12;
  const lagMin = Math.min(...lags, 0), lagMax = Math.max(...lags, 1);
  const x = (lag) => L + (W - L - R) * (lag - lagMin) / Math.max(lagMax - lagMin, 1);
  const y = (v) => T + (H - T - B) * (1 - (v + span) / (2 * span));
  const svg = svgEl('svg', { viewBox: `0 0 ${W} ${H}`, role: 'img', 'aria-label': `${s.name}: cross-correlation over lags ${lagMin} to ${lagMax}, largest |r| ${fmt(s.maxAbs, 3)}, limits ${fmt(lo, 3)} and ${fmt(hi, 3)}; ${s.flagged ? 'outside the limits' : 'within the limits'}` });
  // Axes and ticks.
  svg.append(svgEl('line', { x1: L, x2: W - R, y1: y(0), y2: y(0), stroke: '#1b1f24', 'stroke-width': 0.8 }));
  svg.append(svgEl('line', { x1: L, x2: L, y1: T, y2: H - B, stroke: '#1b1f24', 'stroke-width': 0.8 }));
  for (const v of [-span / 1.12, 0, span / 1.12]) {
    svg.append(svgEl('text', { x: L - 4, y: y(v) + 3.5, 'text-anchor': 'end', 'font-size': 9.5 }, fmt(v, 2)));
  }
  const tickStep = Math.max(1, Math.ceil((lagMax - lagMin) / 8 / 5) * 5);
  for (let lag = Math.ceil(lagMin / tickStep) * tickStep; lag <= lagMax; lag += tickStep) {
    svg.append(svgEl('line', { x1: x(lag), x2: x(lag), y1: H - B, y2: H - B + 3, stroke: '#1b1f24' }));
    svg.append(svgEl('text', { x: x(lag), y: H - B + 13, 'text-anchor': 'middle', 'font-size': 9.5 }, String(lag)));
  }
  svg.append(svgEl('text', { x: (L + W - R) / 2, y: H - 3, 'text-anchor': 'middle', 'font-size': 10, fill: '#555d66' }, 'lag (samples)'));
  const middle = (T + H - B) / 2;
  svg.append(svgEl('text', { x: 10, y: middle, transform: `rotate(-90 10 ${middle})`, 'text-anchor': 'middle', 'font-size': 10, fill: '#555d66', dataset: { axis: 'y' } }, 'corr(ε_u, ε_e)'));
  // Limits: dashed, as in the paper's figures.
  for (const [v, name] of [[hi, 'upper'], [lo, 'lower']]) {
    if (v === null) continue;
    svg.append(svgEl('line', { x1: L, x2: W - R, y1: y(v), y2: y(v), stroke: '#a4161a', 'stroke-width': 1.2, 'stroke-dasharray': '5 3', dataset: { limit: name } }));
  }
  // Stems: a filled square where the value leaves the limits, an open circle inside.
  values.forEach((v, k) => {
    if (!isNum(v)) return; // undefined at this lag (JSON null)
    const outside = (hi !== null && v > hi) || (lo !== null && v < lo);
    const cx = x(lags[k]);
    svg.append(svgEl('line', { x1: cx, x2: cx, y1: y(0), y2: y(v), stroke: outside ? '#a4161a' : '#0072B2', 'stroke-width': 1.3 }));
    svg.append(outside
      ? svgEl('rect', { x: cx - 3, y: y(v) - 3, width: 6, height: 6, fill: '#a4161a' })
      : svgEl('circle', { cx, cy: y(v), r: 2.6, fill: '#fff', stroke: '#0072B2', 'stroke-width': 1.2 }));
  });
  const ij = parseSubName(s.name);
  const caption = ij ? `${s.name}: ${outputName(model, ij[0])} ← ${inputName(model, ij[1])}` : s.name;
  // The key to the marks, in words beside the plot rather than drawn into it.
  const limits = hi !== null ? `limits ${fmt(lo, 3)} and ${fmt(hi, 3)}` : 'no limits';
  const legend = el('figcaption', { class: 'small', dataset: { legend: 'stem' },
    text: `dashed red: ${limits}; ■ a lag outside them, ○ a lag within` });
  return el('figure', { class: `plot${s.flagged ? ' flagged' : ''}`, dataset: { plot: 'stem', submodel: s.name } },
    el('h4', { text: `${caption} ${s.flagged ? '⚠ outside the limits' : '✓ within'}` }), svg, legend);
}
