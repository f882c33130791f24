// @ts-check
// Step 3, the analysis: its options drawn from the service's own schema (AnalysisRequest in
// the OpenAPI document), the job submitted and followed, a stored analysis opened again, and
// the re-run with the extended model.

import { DONE_STATES, api, jobFailure } from './api.js';
import { showSimulationSettings } from './data-step.js';
import { $, $$, el, setStatus } from './dom.js';
import { clearError, fieldProblem, labelOf, showError, trackJob } from './feedback.js';
import { unusableModelError, useModel } from './model-editor.js';
import { METHOD_LABELS, clone, resolveModel, truePlant } from './models.js';
import { showAnalysis } from './results.js';
import { jobsChanged, setDataset, setRerunning, state } from './state.js';

const OPTION_LABELS = {
  family_alpha: 'False-alarm probability, all submodels together',
  identification_fraction: 'Share of samples that estimate (the rest judge)',
  method: 'Method',
  methods: 'Methods',
  structure: 'Decorrelation model',
  structures: 'Decorrelation models',
  paper: "The paper's method",
  max_lag: 'Largest lag of the correlation',
  arx_orders: 'ARX orders tried',
  fir_orders: 'FIR orders tried',
  limits: 'Limits',
  limit: 'Limit',
  limit_sigmas: 'Limit of the correlation, in standard deviations (±k/√N)',
};

const humanise = (key) => OPTION_LABELS[key] || key.replace(/_/g, ' ').replace(/^./, (c) => c.toUpperCase());

/** @param {any} schema a JSON Schema, maybe a $ref @returns {any} */
function resolveSchema(schema) {
  let s = schema || {};
  const schemas = state.schema?.components?.schemas;
  for (let guard = 0; s.$ref && guard < 20; guard++) {
    const name = s.$ref.replace('#/components/schemas/', '');
    s = { ...(schemas?.[name] || {}), description: s.description ?? schemas?.[name]?.description };
  }
  // Option<T> is `oneOf [null, T]` or `type: [T, "null"]`: drop the null.
  const alternatives = s.oneOf || s.anyOf;
  if (alternatives) {
    const real = alternatives.filter((a) => a.type !== 'null');
    if (real.length === 1) return { ...resolveSchema(real[0]), description: s.description ?? real[0].description };
    const consts = real.map(resolveSchema);
    if (consts.every((c) => c.enum || c.const !== undefined)) {
      return { type: 'string', enum: consts.flatMap((c) => c.enum || [c.const]), description: s.description };
    }
  }
  if (Array.isArray(s.type)) {
    const real = s.type.filter((t) => t !== 'null');
    s = { ...s, type: real.length === 1 ? real[0] : real };
  }
  return s;
}

// "(default 0.5, the paper's halves)" → "0.5".
const defaultIn = (description) => /\(default:? ([^),;]*)/i.exec(description || '')?.[1]?.replace(/`/g, '').trim();

export function renderAnalysisOptions() {
  const container = $('#analysis-options');
  const root = resolveSchema({ $ref: '#/components/schemas/AnalysisRequest' });
  // The choice of method first; the rest in the schema's order.
  const props = Object.entries(root.properties || {}).filter(([key]) => key !== 'dataset_id' && key !== 'model')
    .sort(([a], [b]) => Number(b === 'method') - Number(a === 'method'));
  container.replaceChildren(...props.map(([key, schema]) => optionField(key, schema, key)));
  if (!props.length) container.append(el('p', { class: 'hint', text: 'This service offers no options beyond the data and the model.' }));
}

/** @param {string} key @param {any} rawSchema @param {string} path dotted, as the request nests it @returns {HTMLElement} */
function optionField(key, rawSchema, path) {
  const schema = resolveSchema(rawSchema);
  const description = schema.description || rawSchema.description || '';
  const fallback = defaultIn(description);
  const desc = description ? el('p', { class: 'desc', text: description.replace(/\s+/g, ' ').replace(/`/g, '') }) : null;
  const label = humanise(key);
  const common = { dataset: { option: path, kind: '' } };
  if (schema.type === 'object' && schema.properties) {
    return el('fieldset', { dataset: { optionGroup: path } }, el('legend', { text: label }), desc,
      Object.entries(schema.properties).map(([k, s]) => optionField(k, s, `${path}.${k}`)));
  }
  if (schema.enum) {
    common.dataset.kind = 'enum';
    return el('label', {}, label, el('select', common,
      el('option', { value: '', text: fallback ? `default (${fallback})` : 'default' }),
      schema.enum.map((v) => el('option', { value: v, text: METHOD_LABELS[v] || v }))), desc);
  }
  if (schema.type === 'boolean') {
    common.dataset.kind = 'boolean';
    return el('label', {}, label, el('select', common, el('option', { value: '', text: 'default' }),
      el('option', { value: 'true', text: 'yes' }), el('option', { value: 'false', text: 'no' })), desc);
  }
  if (schema.type === 'integer' || schema.type === 'number') {
    common.dataset.kind = schema.type;
    return el('label', {}, label, el('input', {
      ...common, type: 'number', step: schema.type === 'integer' ? '1' : 'any', class: 'num-m', placeholder: fallback ?? 'default',
      min: schema.minimum, max: schema.maximum,
    }), desc);
  }
  if (schema.type === 'array') {
    const items = resolveSchema(schema.items || {});
    if (schema.minItems === 2 && schema.maxItems === 2 && (items.type === 'integer' || items.type === 'number')) {
      const step = items.type === 'integer' ? '1' : 'any';
      return el('label', {}, label, el('span', { class: 'pair', dataset: { option: path, kind: 'pair' } },
        el('input', { type: 'number', step, placeholder: 'from', 'aria-label': `${label} from` }), '…',
        el('input', { type: 'number', step, placeholder: 'to', 'aria-label': `${label} to` })), desc);
    }
    if (items.enum) {
      common.dataset.kind = 'enum-list';
      return el('label', {}, label, el('select', { ...common, multiple: true, size: Math.min(items.enum.length, 4) },
        items.enum.map((v) => el('option', { value: v, text: v }))), desc);
    }
    common.dataset.kind = items.type === 'string' ? 'string-list' : 'number-list';
    return el('label', {}, `${label} (comma-separated)`, el('input', { ...common, type: 'text', placeholder: fallback ?? 'default' }), desc);
  }
  common.dataset.kind = 'string';
  return el('label', {}, label, el('input', { ...common, type: 'text', placeholder: fallback ?? 'default' }), desc);
}

/** @param {Record<string, any>} target @param {string} path @param {unknown} value */
function setPath(target, path, value) {
  const keys = path.split('.');
  let node = target;
  for (const k of keys.slice(0, -1)) node = node[k] ??= {};
  node[keys.at(-1)] = value;
}

/** @returns {Record<string, any>} */
function collectAnalysisOptions() {
  const options = {};
  $$('#analysis-options .invalid').forEach((n) => n.classList.remove('invalid'));
  for (const node of $$('#analysis-options [data-option]')) {
    const { option, kind } = node.dataset;
    let value;
    if (kind === 'pair') {
      const [a, b] = $$('input', node).map((i) => i.valueAsNumber);
      if (Number.isNaN(a) && Number.isNaN(b)) continue;
      if (Number.isNaN(a) || Number.isNaN(b)) throw fieldProblem($$('input', node)[Number.isNaN(a) ? 0 : 1], `${option}: give both ends of the range`);
      value = [a, b];
    } else if (kind === 'enum-list') {
      value = Array.from(node.selectedOptions).map((o) => o.value);
      if (!value.length) continue;
    } else if (node.value === '') {
      continue;
    } else if (kind === 'number' || kind === 'integer') {
      value = node.valueAsNumber;
      if (Number.isNaN(value)) throw fieldProblem(node, `${option} is not a number`);
    } else if (kind === 'boolean') {
      value = node.value === 'true';
    } else if (kind === 'number-list') {
      value = node.value.split(',').map((s) => Number(s.trim()));
      if (value.some(Number.isNaN)) throw fieldProblem(node, `${option}: a comma-separated list of numbers`);
    } else if (kind === 'string-list') {
      value = node.value.split(',').map((s) => s.trim()).filter(Boolean);
    } else {
      value = node.value;
    }
    setPath(options, option, value);
  }
  return options;
}

async function runAnalysis() {
  const box = $('#an-error');
  clearError(box);
  if (!state.dataset) return;
  const unusable = unusableModelError();
  if (unusable) {
    showError(box, unusable, 'Not analysed');
    return;
  }
  let request;
  try {
    const name = $('#an-name').value.trim();
    request = { dataset_id: state.dataset.id, model: state.modelRef, ...(name ? { name } : {}), ...collectAnalysisOptions() };
  } catch (e) {
    showError(box, e, 'Check the analysis options');
    return;
  }
  $('#an-run').disabled = true;
  try {
    await submitAnalysis(request, $('#an-progress'), $('#an-status'));
    // The name was this run's: the next one, on other data or options, gets its own.
    $('#an-name').value = '';
  } catch (e) {
    const input = e.field && $(`#analysis-options [data-option="${CSS.escape(e.field)}"]`);
    if (input) {
      input.classList.add('invalid');
      e.label = labelOf(input);
    }
    showError(box, e, 'The analysis failed');
    setStatus($('#an-status'), '');
  } finally {
    $('#an-run').disabled = !state.dataset;
  }
}

/** @param {Record<string, any>} request @param {HTMLProgressElement} progress @param {HTMLElement} status @returns {Promise<import('./types.js').Job>} */
async function submitAnalysis(request, progress, status) {
  const accepted = await api('/analyses', { method: 'POST', json: request });
  // A reload or a bookmark while it runs comes back to this job.
  history.replaceState(null, '', `#analysis=${accepted.id}`);
  jobsChanged();
  const job = await trackJob('analyses', accepted.id, progress, status, 'Analysis');
  setStatus(status, `Analysis ${job.id} finished.`);
  jobsChanged();
  await showAnalysis(job);
  return job;
}

/**
 * Shows a stored analysis, following it first when it is still running.
 * @param {string} id
 */
export async function openAnalysis(id) {
  const status = $('#an-status');
  clearError($('#an-error'));
  try {
    let job = await api(`/analyses/${encodeURIComponent(id)}`);
    if (!DONE_STATES.has(job.status)) job = await trackJob('analyses', id, $('#an-progress'), status, 'Analysis');
    if (job.status === 'failed') throw jobFailure(job, 'analysis');
    setStatus(status, `Showing analysis ${job.id}.`);
    await showAnalysis(job);
    // Steps 1 and 2 take its model, its data and the settings that simulated them, so that
    // what runs next starts from what is shown.
    useModel(job.request?.model);
    showSimulationSettings(state.result.sim?.request);
    setDataset(state.result.meta, state.result.sim);
  } catch (e) {
    showError($('#an-error'), e, `Analysis ${id}`);
  }
}

/** A new run with the extended model as the controller's model: for simulated data the same
 * plant and settings again, then its analysis; for uploaded data the same data re-analysed. */
async function rerunWithExtended() {
  const { job, report, meta, sim } = state.result;
  const box = $('#rerun-error');
  const status = $('#rerun-status');
  const progress = $('#rerun-progress');
  clearError(box);
  const ext = report.extended_model;
  const options = { ...(job.request || {}) };
  delete options.dataset_id;
  delete options.model;
  // The re-run is the child of this analysis, whatever this one's own parent and name were.
  options.parent_id = job.id;
  options.name = `${job.request?.name || job.id}, re-run with its extended model`;
  const button = $('#res-rerun');
  button.disabled = true;
  setRerunning(true);
  try {
    let datasetId = meta.id;
    if (sim?.request) {
      const request = clone(sim.request);
      const plant = await resolveModel(request.plant);
      const simModel = request.model ? await resolveModel(request.model) : plant;
      request.plant = truePlant(plant, simModel, request.mismatches);
      request.model = ext;
      delete request.mismatches;
      request.name = `${sim.id} again, controller model extended by ${job.id}`;
      const accepted = await api('/simulations', { method: 'POST', json: request });
      jobsChanged();
      const done = await trackJob('simulations', accepted.id, progress, status, 'Re-run simulation');
      datasetId = done.dataset_id;
    }
    await submitAnalysis({ dataset_id: datasetId, model: ext, ...options }, progress, status);
    setStatus(status, `Re-run finished: analysis ${state.result.job.id} used the extended model of ${job.id}.`);
  } catch (e) {
    showError(box, e, 'The re-run failed');
    setStatus(status, '');
  } finally {
    setRerunning(false);
    button.disabled = false;
  }
}

export function wireAnalysisStep() {
  $('#an-run').addEventListener('click', runAnalysis);
  $('#res-rerun').addEventListener('click', rerunWithExtended);
}
