// @ts-check
// The dashboard's one state: what the operator has chosen so far and what the service answered.
// Other modules read it through `state` and change it only through the functions below, which
// tell the subscribers of a topic what changed:
//   'model'    the model in use changed: listener({ model, previous })
//   'dataset'  the data to analyse changed: listener({ dataset, sim })
//   'jobs'     a job was submitted or finished: the list of past runs is out of date
// View resources (uPlot instances, timers) stay with the module that draws them.

/**
 * @type {{ plants: any[], schema: any, modelRef: string | import('./types.js').Model,
 *   model: import('./types.js').Model | null, custom: import('./types.js').Model | null,
 *   modelProblem: string | null, dataset: any, datasetSim: import('./types.js').Job | null,
 *   csvFile: File | null, result: any, rerunning: boolean }}
 */
const current = {
  plants: [], // presets and stored plants, as GET /plants lists them
  schema: null, // the OpenAPI document, for the analysis options
  modelRef: 'wood-berry', // a plant name or an inline model: what requests send
  model: null, // the model JSON in use (for sizes, names, units)
  custom: null, // the model being entered
  modelProblem: null, // why the model being entered cannot be used yet, or null
  dataset: null, // DatasetMeta of the data to analyse
  datasetSim: null, // the simulation view that produced it, when simulated
  csvFile: null, // the file chosen for upload
  result: null, // the analysis shown: { job, report, meta, plot, model, sim }
  rerunning: false, // a re-run with the extended model is under way
};

/** Read-only access to the state. */
export const state = Object.freeze({
  get plants() { return current.plants; },
  get schema() { return current.schema; },
  get modelRef() { return current.modelRef; },
  get model() { return current.model; },
  get custom() { return current.custom; },
  get modelProblem() { return current.modelProblem; },
  get dataset() { return current.dataset; },
  get datasetSim() { return current.datasetSim; },
  get csvFile() { return current.csvFile; },
  get result() { return current.result; },
  get rerunning() { return current.rerunning; },
});

/** @typedef {'model' | 'dataset' | 'jobs'} Topic */

/** @type {Map<Topic, ((detail?: any) => void)[]>} */
const listeners = new Map();

/** @param {Topic} topic @param {(detail?: any) => void} listener */
export function subscribe(topic, listener) {
  if (!listeners.has(topic)) listeners.set(topic, []);
  listeners.get(topic).push(listener);
}

/** @param {Topic} topic @param {any} [detail] */
function publish(topic, detail) {
  for (const listener of listeners.get(topic) || []) listener(detail);
}

/** @param {{ name: string, kind: string, model: import('./types.js').Model, [more: string]: any }[]} items */
export function setPlants(items) {
  current.plants = items;
}

/** @param {any} document the OpenAPI document */
export function setSchema(document) {
  current.schema = document;
}

/**
 * The model requests name (`ref`: a plant name or the inline model) and its JSON.
 * @param {string | import('./types.js').Model} ref @param {import('./types.js').Model} model
 */
export function setModel(ref, model) {
  const previous = current.model;
  current.modelRef = ref;
  current.model = model;
  publish('model', { model, previous });
}

/** @param {import('./types.js').Model | null} model */
export function setCustom(model) {
  current.custom = model;
}

/** Why the model in step 1 cannot be used (it stays the last valid one), or null. @param {string | null} text */
export function setModelProblem(text) {
  current.modelProblem = text;
}

/** @param {any} meta the DatasetMeta @param {import('./types.js').Job | null | undefined} sim the simulation that made it */
export function setDataset(meta, sim) {
  current.dataset = meta;
  current.datasetSim = sim;
  publish('dataset', { dataset: meta, sim });
}

/** @param {File | null | undefined} file */
export function setCsvFile(file) {
  current.csvFile = file || null;
}

/** @param {{ job: import('./types.js').Job, report: import('./types.js').Report, meta: any, plot: import('./types.js').PlotSource, model: import('./types.js').Model, sim: import('./types.js').Job | null }} result */
export function setResult(result) {
  current.result = result;
}

/** @param {boolean} on */
export function setRerunning(on) {
  current.rerunning = on;
}

/** A job was submitted or has finished. */
export function jobsChanged() {
  publish('jobs');
}
