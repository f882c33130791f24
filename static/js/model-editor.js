// @ts-check
// Step 1, the controller model: a preset or stored plant, or one entered in the gain / τ /
// dead-time table or as JSON, checked as it is typed and by the service when saved.

import { ApiError, api } from './api.js';
import { $, $$, el, setStatus, setupTabs } from './dom.js';
import { clearError, labelOf, showError } from './feedback.js';
import { fmt, isNum } from './format.js';
import { clone, dims, inputName, outputName, subName, submodelText, unitsFor, withUnit } from './models.js';
import { setCustom, setModel, setModelProblem, setPlants, state, subscribe } from './state.js';

/** @param {string} [selectName] the plant to select once listed */
export async function loadPlants(selectName) {
  const list = await api('/plants');
  setPlants(list.items);
  const select = $('#preset-select');
  const current = selectName ?? select.value ?? 'wood-berry';
  select.replaceChildren();
  const groups = [['preset', 'Presets'], ['user', 'Stored plants']];
  for (const [kind, label] of groups) {
    const items = state.plants.filter((p) => p.kind === kind);
    if (!items.length) continue;
    select.append(el('optgroup', { label }, items.map((p) => el('option', { value: p.name, text: p.name }))));
  }
  select.value = state.plants.some((p) => p.name === current) ? current : (state.plants[0]?.name ?? '');
  if ($('input[name="model-source"]:checked').value === 'preset') usePreset();
}

function usePreset() {
  const plant = state.plants.find((p) => p.name === $('#preset-select').value);
  if (!plant) return;
  const model = plant.model;
  const { p, m } = dims(model);
  const u = unitsFor(model);
  setStatus($('#preset-desc'), `${plant.description ? `${plant.description} · ` : ''}${p} outputs × ${m} inputs · ${channelsWithUnits(model)} · Ts = ${fmt(model.ts)} ${u.time}.`);
  setModelProblem(null);
  setModel(plant.name, model);
}

/**
 * Every channel with its unit, the way an engineer reads a plant: "outputs XD (wt %), XB (wt %)
 * ← inputs R (lb/min), S (lb/min)"; a channel the model gives no unit says so.
 * @param {import('./types.js').Model} model @returns {string}
 */
export function channelsWithUnits(model) {
  const u = unitsFor(model);
  const { p, m } = dims(model);
  const list = (n, name, unit) => Array.from({ length: n }, (_, k) => `${name(model, k)} (${unit(k) || 'no unit given'})`).join(', ');
  return `outputs ${list(p, outputName, u.output)} ← inputs ${list(m, inputName, u.input)}`;
}

/**
 * The model as a table of submodels; cells that differ from `original` are marked.
 * @param {HTMLElement} container @param {import('./types.js').Model} model @param {import('./types.js').Model | null} [original] the model it extends, whose changed cells are marked
 */
export function renderModelView(container, model, original) {
  const u = unitsFor(model);
  const { p, m } = dims(model);
  const head = el('tr', {}, el('th', { scope: 'col', text: 'output ← input' }),
    Array.from({ length: m }, (_, j) => el('th', { scope: 'col', text: withUnit(inputName(model, j), u.input(j)) })));
  const rows = model.submodels.map((row, i) => el('tr', {},
    el('th', { scope: 'row', text: withUnit(outputName(model, i), u.output(i)) }),
    row.map((sub, j) => {
      const before = original?.submodels?.[i]?.[j];
      const changed = before && JSON.stringify(before) !== JSON.stringify(sub);
      return el('td', { class: `text${changed ? ' changed' : ''}`, dataset: { submodel: subName(i, j) } },
        el('strong', { text: `${subName(i, j)} ` }), submodelText(sub, u.time),
        changed ? el('span', { class: 'small' }, el('br'), `was ${submodelText(before, u.time)}`) : null);
    })));
  container.replaceChildren(el('table', { class: 'data grid-table' },
    el('caption', { text: `Ts = ${fmt(model.ts)} ${u.time}; ${p} × ${m} submodels` }),
    el('thead', {}, head), el('tbody', {}, rows)));
}

// -- entering a model

const PARAMETER_NAMES = { gain: 'gain K', tau: 'time constant τ', delay: 'dead time' };

/** @param {import('./types.js').Model | null} [from] */
function startCustom(from = state.model) {
  setCustom(clone(from || { ts: 1, submodels: [[{ gain: 1, tau: 1, delay: 0 }]] }));
  $('#model-json').value = JSON.stringify(state.custom, null, 2);
  renderCustomTable();
  checkCustom();
}

function renderCustomTable() {
  const model = state.custom;
  const { p, m } = dims(model);
  $('#model-n-out').value = p;
  $('#model-n-in').value = m;
  $('#model-ts').value = model.ts;
  $('#model-inputs').value = (model.inputs || []).join(', ');
  $('#model-outputs').value = (model.outputs || []).join(', ');
  const table = $('#model-table');
  const caption = table.querySelector('caption');
  const u = unitsFor(model);
  const head = el('tr', {}, el('th', { text: '' }), Array.from({ length: m }, (_, j) => el('th', { scope: 'col', text: withUnit(inputName(model, j), u.input(j)) })));
  const body = model.submodels.map((row, i) => el('tr', {}, el('th', { scope: 'row', text: withUnit(outputName(model, i), u.output(i)) }),
    row.map((sub, j) => {
      const path = `submodels[${i}][${j}]`;
      if (sub.num || sub.den) {
        return el('td', { dataset: { path } }, el('span', { text: `${subName(i, j)}: rational (${submodelText(sub, '')}); edit it in the JSON tab` }));
      }
      const field = (key, label, value) => el('label', {}, label, el('input', {
        type: 'number', step: 'any', value: value ?? 0, dataset: { path: `${path}.${key}`, i, j, key },
        'aria-label': `${subName(i, j)} ${label}`,
      }));
      return el('td', {}, el('div', { class: 'cell' },
        el('span', { class: 'tag', text: subName(i, j) }),
        field('gain', 'gain K', sub.gain), field('tau', 'τ', sub.tau), field('delay', 'dead time', sub.delay)));
    })));
  table.replaceChildren(caption, el('thead', {}, head), el('tbody', {}, body));
}

/** @param {string} text @returns {string[] | undefined} */
function splitNames(text) {
  const names = text.split(',').map((s) => s.trim()).filter(Boolean);
  return names.length ? names : undefined;
}

/** @param {Event} event an input in the table or its sizes */
function customFromTable(event) {
  const model = state.custom;
  const target = /** @type {HTMLInputElement} */ (event.target);
  if (target.dataset.key) {
    const { i, j, key } = target.dataset;
    const value = target.valueAsNumber;
    model.submodels[i][j][key] = Number.isNaN(value) ? null : value;
  } else if (target.id === 'model-n-out' || target.id === 'model-n-in') {
    const p = Math.max(1, Math.min(9, $('#model-n-out').valueAsNumber || 1));
    const m = Math.max(1, Math.min(9, $('#model-n-in').valueAsNumber || 1));
    model.submodels = Array.from({ length: p }, (_, i) => Array.from({ length: m }, (_, j) =>
      model.submodels[i]?.[j] ?? { gain: i === j ? 1 : 0, tau: 1, delay: 0 }));
    for (const key of ['inputs', 'outputs']) {
      const n = key === 'inputs' ? m : p;
      if (model[key]) model[key] = Array.from({ length: n }, (_, k) => model[key][k] ?? `${key[0]}${k + 1}`);
    }
    renderCustomTable();
  } else if (target.id === 'model-ts') {
    model.ts = target.valueAsNumber;
  } else if (target.id === 'model-inputs') {
    model.inputs = splitNames(target.value);
  } else if (target.id === 'model-outputs') {
    model.outputs = splitNames(target.value);
  }
  // {"gain":0} is the wire form of "no path".
  for (const row of model.submodels) {
    row.forEach((sub, j) => {
      if (!sub.num && !sub.den && sub.gain === 0) row[j] = { gain: 0 };
    });
  }
  $('#model-json').value = JSON.stringify(model, null, 2);
  checkCustom();
}

let jsonTimer = 0;
function customFromJson() {
  clearTimeout(jsonTimer);
  jsonTimer = setTimeout(() => {
    const text = $('#model-json').value;
    let parsed;
    try {
      parsed = JSON.parse(text);
    } catch (e) {
      $('#model-json').classList.add('invalid');
      showError($('#model-error'), new ApiError(0, 'invalid_json', `the JSON does not parse: ${e.message}`, null));
      setModelProblem('its JSON does not parse');
      return;
    }
    setCustom(parsed);
    if (checkCustom()) renderCustomTable();
  }, 250);
}

/** Shape checks that need no service; the service's own checks run on save and on use. */
function checkCustom() {
  const model = state.custom;
  const problem = (() => {
    if (!model || typeof model !== 'object' || Array.isArray(model)) return ['model', 'a model is an object {"ts", "submodels"}'];
    if (!isNum(model.ts) || model.ts <= 0) return ['model.ts', 'ts (the sample time) must be a positive number'];
    if (!Array.isArray(model.submodels) || !model.submodels.length) return ['model.submodels', 'submodels must be a list of rows, one per output'];
    const m = Array.isArray(model.submodels[0]) ? model.submodels[0].length : 0;
    for (const [i, row] of model.submodels.entries()) {
      if (!Array.isArray(row) || !row.length || row.length !== m) return [`model.submodels[${i}]`, `every row needs the same number (${m || '≥ 1'}) of submodels`];
      for (const [j, sub] of row.entries()) {
        if (!sub || typeof sub !== 'object') return [`model.submodels[${i}][${j}]`, 'a submodel is an object'];
        for (const key of ['gain', 'tau', 'delay']) {
          const path = `model.submodels[${i}][${j}].${key}`;
          if (key in sub && !isNum(sub[key])) return [path, `${subName(i, j)}: ${PARAMETER_NAMES[key]} must be a number`];
          // The service refuses these too, but only once a simulation or an analysis sends them.
          if (key !== 'gain' && sub[key] < 0) return [path, `${subName(i, j)}: the ${PARAMETER_NAMES[key]} is ${fmt(sub[key])}; it must be zero or more`];
        }
      }
    }
    return null;
  })();
  $$('#model-table .invalid, #model-json.invalid').forEach((n) => {
    n.classList.remove('invalid');
    n.removeAttribute('aria-invalid');
  });
  if (problem) {
    const error = new ApiError(0, 'invalid_model', problem[1], problem[0]);
    error.label = markModelField(problem[0]);
    showError($('#model-error'), error);
    setModelProblem(problem[1]);
    return false;
  }
  clearError($('#model-error'));
  setModelProblem(null);
  setStatus($('#model-status'), 'The model is used inline by the next simulation and analysis; save it to reuse it by name.');
  setModel(clone(model), clone(model));
  return true;
}

/**
 * Marks the table's input of `field` (a path such as `model.submodels[0][1].tau`), or the
 * JSON when the table has none; returns what the page calls it.
 * @param {string | null} field
 */
function markModelField(field) {
  const path = (field || '').replace(/^model\./, '');
  const input = path && $(`#model-table [data-path="${CSS.escape(path)}"]`);
  const marked = input || $('#model-json');
  marked.classList.add('invalid');
  marked.setAttribute('aria-invalid', 'true');
  return input ? labelOf(input) : 'the model JSON';
}

/**
 * Shows the preset picker or the model entry.
 * @param {'preset' | 'custom'} source
 */
function showSource(source) {
  $$('input[name="model-source"]').forEach((r) => { r.checked = r.value === source; });
  $('#custom-model').hidden = source !== 'custom';
  $('#preset-wrap').hidden = source === 'custom';
}

async function saveCustom() {
  const name = $('#model-name').value.trim();
  clearError($('#model-error'));
  if (!name) {
    $('#model-name').focus();
    showError($('#model-error'), new ApiError(0, 'missing_field', 'give the model a name to save it under', 'name'));
    return;
  }
  try {
    await api('/plants', { method: 'POST', json: { name, model: state.custom } });
    showSource('preset');
    await loadPlants(name);
    setStatus($('#model-status'), `The service accepted the model and stored it as “${name}”.`);
  } catch (e) {
    if (e.field) e.label = markModelField(e.field);
    showError($('#model-error'), e, 'The service refused the model');
  }
}

/**
 * The error to show instead of running when the model being entered has a problem: the
 * requests would otherwise carry the last valid model, not the one on screen.
 * @returns {Error | null}
 */
export function unusableModelError() {
  if (!state.modelProblem) return null;
  return new ApiError(0, 'invalid_model', `the model in step 1 cannot be used yet: ${state.modelProblem}`, 'model');
}

/**
 * Makes step 1 use `ref`, as a stored analysis names its model: a preset or stored plant's
 * name, or an inline model.
 * @param {string | import('./types.js').Model | undefined} ref
 */
export function useModel(ref) {
  clearError($('#model-error'));
  if (ref && typeof ref === 'object') {
    showSource('custom');
    startCustom(ref);
    return;
  }
  if (!state.plants.some((p) => p.name === ref)) {
    setStatus($('#model-status'), `The analysis used the plant “${ref}”, which is no longer stored; step 1 keeps its model.`);
    return;
  }
  showSource('preset');
  $('#preset-select').value = ref;
  usePreset();
}

/**
 * Makes `model` the one being entered in step 1 (the extended model of a result).
 * @param {import('./types.js').Model} model
 */
export function adoptModel(model) {
  showSource('custom');
  startCustom(model);
  $('#step-model').scrollIntoView({ block: 'start' });
}

export function wireModelEditor() {
  subscribe('model', ({ model }) => renderModelView($('#model-view'), model));
  setupTabs($('#custom-model .tabs'));
  for (const radio of $$('input[name="model-source"]')) {
    radio.addEventListener('change', () => {
      const custom = radio.value === 'custom' && radio.checked;
      $('#custom-model').hidden = !custom;
      $('#preset-wrap').hidden = custom;
      clearError($('#model-error'));
      if (custom) startCustom();
      else usePreset();
    });
  }
  $('#preset-select').addEventListener('change', usePreset);
  $('#panel-model-table').addEventListener('change', customFromTable);
  $('#model-json').addEventListener('input', customFromJson);
  $('#model-save').addEventListener('click', saveCustom);
}
