// @ts-check
// Step 2, the closed-loop data: simulated here (the model with the mismatches set in the
// grid) or a stored dataset; an upload is upload.js's.

import { ApiError, api } from './api.js';
import { $, $$, el, setStatus, setupTabs } from './dom.js';
import { clearError, fieldProblem, labelOf, showError, trackJob } from './feedback.js';
import { fmtTime, isNum } from './format.js';
import { unusableModelError, useModel } from './model-editor.js';
import { describeMismatches, dims, inputName, isZeroPath, outputName, parseSubName, sameList, subName, unitsFor, withUnit } from './models.js';
import { jobsChanged, setDataset, state, subscribe } from './state.js';

// ---------------------------------------------------------------- simulation

const MM_KEYS = [['gain', 'gain ×', 1], ['tau', 'τ ×', 1], ['delay', 'dead time +', 0]];

function renderMismatchTable() {
  const model = state.model;
  const { p, m } = dims(model);
  const u = unitsFor(model);
  const table = $('#mismatch-table');
  const caption = table.querySelector('caption');
  const head = el('tr', {}, el('th', { text: 'output ← input' }),
    Array.from({ length: m }, (_, j) => el('th', { scope: 'col', text: withUnit(inputName(model, j), u.input(j)) })));
  const body = Array.from({ length: p }, (_, i) => el('tr', {}, el('th', { scope: 'row', text: withUnit(outputName(model, i), u.output(i)) }),
    Array.from({ length: m }, (_, j) => {
      const zero = isZeroPath(model.submodels[i][j]);
      const inputs = MM_KEYS.map(([key, label, value]) => el('label', {},
        key === 'delay' ? `${label} (${u.time})` : label,
        el('input', {
          type: 'number', step: key === 'delay' ? '0.5' : '0.01', value, id: `mm-${i + 1}-${j + 1}-${key}`,
          min: key === 'tau' ? '0.01' : null, dataset: { i, j, key, default: value }, disabled: zero,
          'aria-label': `${subName(i, j)} ${label}${key === 'delay' ? ` (${u.time})` : ''}`,
        })));
      return el('td', { dataset: { submodel: subName(i, j) } }, el('div', { class: 'cell' },
        el('span', { class: 'tag', text: zero ? `${subName(i, j)} (no path)` : subName(i, j) }), inputs));
    })));
  table.replaceChildren(caption, el('thead', {}, head), el('tbody', {}, body));
  markMismatches();
}

function markMismatches() {
  for (const td of $$('#mismatch-table td[data-submodel]')) {
    const changed = $$('input', td).some((input) => input.value !== '' && Number(input.value) !== Number(input.dataset.default));
    td.classList.toggle('changed', changed);
    const tag = $('.tag', td);
    tag.textContent = `${td.dataset.submodel}${changed ? ' ◆ mismatch' : ''}`;
  }
}

/** @returns {{ submodel: string, gain?: number, tau?: number, delay?: number }[]} */
function collectMismatches() {
  const out = [];
  for (const td of $$('#mismatch-table td[data-submodel]')) {
    const entry = { submodel: td.dataset.submodel };
    let changed = false;
    for (const input of $$('input', td)) {
      const value = input.valueAsNumber;
      if (Number.isNaN(value)) throw fieldProblem(input, `${td.dataset.submodel}: the ${input.dataset.key} value is empty or not a number`);
      if (value !== Number(input.dataset.default)) {
        entry[input.dataset.key] = value;
        changed = true;
      }
    }
    if (changed) out.push(entry);
  }
  return out;
}

/**
 * The paper's defaults for a 2×2; the service's generic ones otherwise (MpcSettings::for_size).
 * @param {import('./types.js').Model} model
 */
function simDefaults(model) {
  const { p, m } = dims(model);
  const paper = p === 2 && m === 2;
  return {
    sigma: paper ? [0.001, 0.0001] : Array(p).fill(0.001),
    band: 0.004,
    levels: paper ? [[-3, 3], [-0.3, 0.3]] : Array.from({ length: p }, () => [-1, 1]),
    prediction_horizon: 30,
    control_horizon: 20,
    input_weights: Array(m).fill(0),
    input_rate_weights: Array(m).fill(0.1),
    output_weights: paper ? [1.5, 1] : Array(p).fill(1),
    input_rate_bounds: Array.from({ length: m }, () => [-10, 10]),
    output_bounds: paper ? [[-96, 4], [-0.5, 99.5]] : Array.from({ length: p }, () => [null, null]),
    slack_weight: 1e5,
  };
}

/** A feed step of 0.05 lb/min moves XD by about 0.19 wt %; a random walk of σ 0.001 per
 * sample drifts about as far over the paper's 2000 samples. */
const DIST_SIZES = { steps: 0.05, random_walk: 0.001 };

function renderSimAdvanced() {
  const model = state.model;
  const d = simDefaults(model);
  const u = unitsFor(model);
  const { p, m } = dims(model);
  /** @type {(id: string, value: any, label: string, extra?: { placeholder?: string, min?: number }) => any} */
  const num = (id, value, label, extra = {}) => el('label', {}, label,
    el('input', { type: 'number', step: 'any', id, value: value ?? '', class: 'num-m', placeholder: extra.placeholder, min: extra.min }));
  /** @type {(id: string, ends: any[], label: string) => any} */
  const pair = (id, [lo, hi], label) => el('label', {}, label, el('span', { class: 'pair' },
    el('input', { type: 'number', step: 'any', id: `${id}-lo`, value: lo ?? '', placeholder: '−∞', 'aria-label': `${label} low` }),
    '…',
    el('input', { type: 'number', step: 'any', id: `${id}-hi`, value: hi ?? '', placeholder: '+∞', 'aria-label': `${label} high` })));
  const outLabel = (i) => withUnit(outputName(model, i), u.output(i));
  const inLabel = (j) => withUnit(inputName(model, j), u.input(j));
  $('#sim-advanced').replaceChildren(
    el('fieldset', {}, el('legend', { text: 'Output noise (white, σ)' }),
      Array.from({ length: p }, (_, i) => num(`sim-sigma-${i + 1}`, d.sigma[i], `σ ${outLabel(i)}`, { min: 0 })),
      num('sim-colour', null, 'colouring pole a (blank: white)', { placeholder: 'white' })),
    el('fieldset', {}, el('legend', { text: 'Unmeasured disturbance (Wood-Berry feed paths; 2×2 plants)' }),
      el('label', {}, 'kind', el('select', {
        id: 'sim-dist-kind', disabled: !(p === 2 && m === 2),
        onchange: (e) => { $('#sim-dist-size').value = DIST_SIZES[e.target.value] ?? ''; },
      }, el('option', { value: '', text: 'none' }), el('option', { value: 'steps', text: 'step' }),
      el('option', { value: 'random_walk', text: 'random walk' }))),
      num('sim-dist-size', DIST_SIZES.steps, 'size (step) or σ per sample (random walk)'),
      num('sim-dist-at', Math.floor(Number($('#sim-n').value) / 2) || 0, 'step at sample', { min: 0 })),
    el('fieldset', {}, el('legend', { text: 'Setpoints: PRBS' }),
      num('sim-band', d.band, 'band [0 b] (0.004: each level held 250 samples)', { min: 0 }),
      Array.from({ length: p }, (_, i) => pair(`sim-level-${i + 1}`, d.levels[i], `levels ${outLabel(i)}`))),
    el('fieldset', {}, el('legend', { text: 'MPC horizons and weights' }),
      num('mpc-ph', d.prediction_horizon, 'prediction horizon (samples)', { min: 1 }),
      num('mpc-ch', d.control_horizon, 'control horizon (samples)', { min: 1 }),
      Array.from({ length: m }, (_, j) => num(`mpc-wu-${j + 1}`, d.input_weights[j], `input weight ${inputName(model, j)}`)),
      Array.from({ length: m }, (_, j) => num(`mpc-wdu-${j + 1}`, d.input_rate_weights[j], `input-rate weight ${inputName(model, j)}`)),
      Array.from({ length: p }, (_, i) => num(`mpc-wy-${i + 1}`, d.output_weights[i], `output weight ${outputName(model, i)}`)),
      num('mpc-slack', d.slack_weight, 'output-bound violation penalty', { min: 0 })),
    el('fieldset', {}, el('legend', { text: 'MPC bounds (deviation variables; blank: none)' }),
      Array.from({ length: m }, (_, j) => pair(`mpc-du-${j + 1}`, d.input_rate_bounds[j], `input rate ${inLabel(j)} per sample`)),
      Array.from({ length: p }, (_, i) => pair(`mpc-y-${i + 1}`, d.output_bounds[i], `output ${outLabel(i)}`))),
  );
}

/** @param {string} id @param {{ optional?: boolean }} [options] @returns {number | null} */
function readNumber(id, { optional = false } = {}) {
  const input = /** @type {HTMLInputElement} */ (document.getElementById(id));
  const value = input.valueAsNumber;
  if (Number.isNaN(value)) {
    if (optional) return null;
    throw fieldProblem(input, `${input.closest('label')?.firstChild?.textContent?.trim() || id} is empty or not a number`);
  }
  return value;
}

/** @returns {Record<string, any>} */
function simulationRequest() {
  const { p, m } = dims(state.model);
  $$('#panel-sim .invalid').forEach((n) => n.classList.remove('invalid'));
  const range = (n, f) => Array.from({ length: n }, (_, k) => f(k + 1));
  const bounds = (id) => [readNumber(`${id}-lo`, { optional: true }), readNumber(`${id}-hi`, { optional: true })];
  const request = {
    plant: state.modelRef,
    mismatches: collectMismatches(),
    n_samples: readNumber('sim-n'),
    seed: readNumber('sim-seed'),
    noise: { sigma: range(p, (i) => readNumber(`sim-sigma-${i}`)) },
    setpoints: { band: readNumber('sim-band'), levels: range(p, (i) => [readNumber(`sim-level-${i}-lo`), readNumber(`sim-level-${i}-hi`)]) },
    mpc: {
      prediction_horizon: readNumber('mpc-ph'),
      control_horizon: readNumber('mpc-ch'),
      input_weights: range(m, (j) => readNumber(`mpc-wu-${j}`)),
      input_rate_weights: range(m, (j) => readNumber(`mpc-wdu-${j}`)),
      output_weights: range(p, (i) => readNumber(`mpc-wy-${i}`)),
      input_rate_bounds: range(m, (j) => bounds(`mpc-du-${j}`)),
      output_bounds: range(p, (i) => bounds(`mpc-y-${i}`)),
      slack_weight: readNumber('mpc-slack'),
    },
  };
  const kind = $('#sim-dist-kind').value;
  if (kind === 'steps') request.disturbance = { signal: { kind, steps: [{ at: readNumber('sim-dist-at'), size: readNumber('sim-dist-size') }] } };
  if (kind === 'random_walk') request.disturbance = { signal: { kind, sigma: readNumber('sim-dist-size') } };
  const colour = readNumber('sim-colour', { optional: true });
  if (colour !== null) request.noise.colour = colour;
  const name = $('#sim-name').value.trim();
  if (name) request.name = name;
  return request;
}

/**
 * Puts the service's field path (`mismatches[0].gain`, `mpc.prediction_horizon`) on the
 * input, and names the input in the error.
 * @param {import('./api.js').ApiError} error
 */
function markSimField(error) {
  const field = error.field;
  if (!field) return;
  const ids = {
    n_samples: 'sim-n', seed: 'sim-seed', 'setpoints.band': 'sim-band', 'mpc.prediction_horizon': 'mpc-ph',
    'mpc.control_horizon': 'mpc-ch', 'mpc.slack_weight': 'mpc-slack', 'noise.colour': 'sim-colour',
    'disturbance.signal.steps': 'sim-dist-at', 'disturbance.signal.sigma': 'sim-dist-size', 'disturbance.path': 'sim-dist-kind',
  };
  const input = ids[field] && document.getElementById(ids[field]);
  if (!input) return;
  input.classList.add('invalid');
  error.label = labelOf(input);
}

async function runSimulation() {
  const box = $('#sim-error');
  clearError(box);
  const unusable = unusableModelError();
  if (unusable) {
    showError(box, unusable, 'Not simulated');
    return;
  }
  let request;
  try {
    request = simulationRequest();
  } catch (e) {
    showError(box, e, 'Check the simulation settings');
    return;
  }
  await followSimulation(async () => {
    const accepted = await api('/simulations', { method: 'POST', json: request });
    // A reload while it runs comes back to this job (see resumeSimulation).
    history.replaceState(null, '', `#simulation=${accepted.id}`);
    jobsChanged();
    return accepted.id;
  });
}

/**
 * Follows the simulation that `start` submits or names until its data are the data to
 * analyse, with the Simulate button held and any failure shown in step 2.
 * @param {() => Promise<string>} start submits or names the job; its id
 */
async function followSimulation(start) {
  const box = $('#sim-error');
  const button = $('#sim-run');
  button.disabled = true;
  try {
    const id = await start();
    const job = await trackJob('simulations', id, $('#sim-progress'), $('#sim-status'), 'Simulation');
    const meta = await api(`/datasets/${encodeURIComponent(job.dataset_id)}`);
    setDataset(meta, job);
    setStatus($('#sim-status'), `Simulation ${job.id} finished: dataset ${meta.id}.`);
  } catch (e) {
    if (e instanceof ApiError) markSimField(e);
    showError(box, e, 'The simulation failed');
    setStatus($('#sim-status'), '');
  } finally {
    button.disabled = false;
    jobsChanged();
  }
}

/**
 * Takes up the simulation the address names (`#simulation=ID`): after a reload while it ran,
 * or from a link, step 1 takes its controller's model, step 2 its settings, its progress is
 * followed again and its data become the data to analyse.
 * @param {string} id @returns {Promise<void>}
 */
export function resumeSimulation(id) {
  clearError($('#sim-error'));
  return followSimulation(async () => {
    const job = await api(`/simulations/${encodeURIComponent(id)}`);
    useModel(job.request?.model ?? job.request?.plant);
    showSimulationSettings(job.request);
    return id;
  });
}

/**
 * Step 2's settings as a stored simulation `request` gave them, once step 1 holds its model:
 * an opened run shows what it injected and how it ran, and simulating again changes only what
 * is edited. A setting the request left out shows its default.
 * @param {Record<string, any> | undefined} request
 */
export function showSimulationSettings(request) {
  if (!request) return;
  /** @type {(id: string, value: unknown) => void} */
  const put = (id, value) => {
    const input = /** @type {HTMLInputElement | null} */ (document.getElementById(id));
    if (input && (isNum(value) || value === null || typeof value === 'string')) input.value = value === null ? '' : String(value);
  };
  /** @type {(list: unknown[] | undefined, id: string) => void} */
  const each = (list, id) => (list || []).forEach((v, k) => put(`${id}-${k + 1}`, v));
  /** @type {(list: any[][] | undefined, id: string) => void} */
  const ends = (list, id) => (list || []).forEach(([lo, hi], k) => {
    put(`${id}-${k + 1}-lo`, lo);
    put(`${id}-${k + 1}-hi`, hi);
  });
  put('sim-n', request.n_samples);
  put('sim-seed', request.seed);
  put('sim-name', request.name ?? '');
  renderMismatchTable();
  for (const mm of request.mismatches || []) {
    const at = parseSubName(mm.submodel);
    if (at) for (const [key] of MM_KEYS) put(`mm-${at[0] + 1}-${at[1] + 1}-${key}`, mm[key]);
  }
  markMismatches();
  // The defaults first (they follow the model and the record's length), then the request's.
  renderSimAdvanced();
  each(request.noise?.sigma, 'sim-sigma');
  put('sim-colour', request.noise?.colour);
  put('sim-band', request.setpoints?.band);
  ends(request.setpoints?.levels, 'sim-level');
  const mpc = request.mpc || {};
  put('mpc-ph', mpc.prediction_horizon);
  put('mpc-ch', mpc.control_horizon);
  put('mpc-slack', mpc.slack_weight);
  each(mpc.input_weights, 'mpc-wu');
  each(mpc.input_rate_weights, 'mpc-wdu');
  each(mpc.output_weights, 'mpc-wy');
  ends(mpc.input_rate_bounds, 'mpc-du');
  ends(mpc.output_bounds, 'mpc-y');
  const signal = request.disturbance?.signal;
  if (signal) {
    put('sim-dist-kind', signal.kind);
    put('sim-dist-size', signal.kind === 'steps' ? signal.steps?.[0]?.size : signal.sigma);
    put('sim-dist-at', signal.steps?.[0]?.at);
  }
}

// ---------------------------------------------------------------- stored datasets

async function loadDatasets() {
  const list = await api('/datasets?limit=200');
  const select = $('#dataset-select');
  select.replaceChildren(...list.items.map((d) => el('option', {
    value: d.id,
    text: `${d.name ? `${d.name} · ` : ''}${d.id} · ${d.n_samples} samples · ${d.n_outputs}×${d.n_inputs} · ${d.source} · ${fmtTime(d.created_at)}`,
  })));
  if (!list.items.length) select.append(el('option', { value: '', text: 'no datasets stored yet' }));
  return list.items;
}

async function useStoredDataset() {
  const id = $('#dataset-select').value;
  clearError($('#dataset-error'));
  if (!id) return;
  try {
    const meta = await api(`/datasets/${encodeURIComponent(id)}`);
    const sim = meta.simulation_id ? await api(`/simulations/${encodeURIComponent(meta.simulation_id)}`) : null;
    setDataset(meta, sim);
  } catch (e) {
    showError($('#dataset-error'), e, 'Could not open the dataset');
  }
}

// ---------------------------------------------------------------- the data to analyse

export function updateDataCurrent() {
  const node = $('#data-current');
  const meta = state.dataset;
  $('#an-run').disabled = !meta;
  if (!meta) {
    node.textContent = 'No data yet: simulate, upload or pick a stored dataset.';
    delete node.dataset.datasetId;
    return;
  }
  node.dataset.datasetId = meta.id;
  const sim = state.datasetSim;
  const origin = meta.source === 'simulation' && sim ? `simulated by ${sim.id}, ${describeMismatches(sim.request)}` : meta.source;
  let text = `Data to analyse: ${meta.name ? `${meta.name} · ` : ''}${meta.id} — ${meta.n_samples} samples, ${meta.n_inputs} inputs, ${meta.n_outputs} outputs${meta.has_model_predictions ? ', with model predictions' : ''} (${origin}).`;
  if (state.model) {
    const { p, m } = dims(state.model);
    if (p !== meta.n_outputs || m !== meta.n_inputs) text += ` Note: the model above is ${p}×${m}, the data ${meta.n_outputs}×${meta.n_inputs}.`;
  }
  node.textContent = text;
}

/**
 * The grid and the settings follow the model's size and channel names.
 * @param {{ model: import('./types.js').Model, previous: import('./types.js').Model | null }} change
 */
function followModel({ model, previous }) {
  const resized = !previous || dims(previous).p !== dims(model).p || dims(previous).m !== dims(model).m ||
    !sameList(previous.inputs, model.inputs) || !sameList(previous.outputs, model.outputs);
  if (resized) {
    renderMismatchTable();
    renderSimAdvanced();
  }
  updateDataCurrent();
}

export function wireDataStep() {
  subscribe('model', followModel);
  subscribe('dataset', updateDataCurrent);
  setupTabs($('#step-data .tabs'), (tab) => {
    if (tab.id === 'tab-existing') loadDatasets().catch((e) => showError($('#dataset-error'), e, 'Could not list the datasets'));
  });
  $('#mismatch-table').addEventListener('input', (e) => {
    e.target.classList.remove('invalid');
    markMismatches();
  });
  $('#mm-clear').addEventListener('click', () => {
    for (const input of $$('#mismatch-table input')) input.value = input.dataset.default;
    markMismatches();
  });
  $('#mm-paper').addEventListener('click', () => {
    $('#mm-clear').click();
    const gain = $('#mm-1-1-gain');
    gain.value = '0.7692';
    markMismatches();
    gain.focus();
  });
  $('#sim-run').addEventListener('click', runSimulation);
  $('#dataset-use').addEventListener('click', useStoredDataset);
  $('#dataset-refresh').addEventListener('click', () => loadDatasets().catch((e) => showError($('#dataset-error'), e, 'Could not list the datasets')));
}
