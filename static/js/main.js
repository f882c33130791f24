// @ts-check
// mpmscope dashboard: the whole workflow (model → data → analysis → results) over the JSON
// API alone. Native ES modules, no build step; uPlot (vendored) draws the time series, SVG the
// rest. Every failure is shown where it happened, with the API's code, message and field.
// This module wires the steps together and starts the page.

import { api } from './api.js';
import { openAnalysis, renderAnalysisOptions, wireAnalysisStep } from './analysis-step.js';
import { resumeSimulation, updateDataCurrent, wireDataStep } from './data-step.js';
import { $, setStatus } from './dom.js';
import { showError } from './feedback.js';
import { loadPlants, wireModelEditor } from './model-editor.js';
import { wirePreview } from './preview.js';
import { wireResults } from './results.js';
import { refreshRunsSoon, wireRuns } from './runs.js';
import { setSchema, state } from './state.js';
import { wireUpload } from './upload.js';

window.addEventListener('error', (event) => showError($('#app-error'), event.error || new Error(event.message), 'Unexpected fault'));
window.addEventListener('unhandledrejection', (event) => {
  const reason = event.reason instanceof Error ? event.reason : new Error(String(event.reason));
  showError($('#app-error'), reason, 'Unexpected fault');
});

/** @returns {Promise<void>} */
async function health() {
  try {
    const h = await api('/healthz');
    setStatus($('#health'), `Service ${h.status}${h.reason ? ` (${h.reason})` : ''} · v${h.version} · ${h.workers} workers · ${h.running} running, ${h.queued} queued`);
  } catch (e) {
    setStatus($('#health'), `Service unreachable: ${e.message}`);
  }
}

/** @returns {Promise<void>} */
async function start() {
  // Step 1 before step 2: a new model redraws its own view before the data step follows it.
  wireModelEditor();
  wireDataStep();
  wireUpload();
  wirePreview();
  wireAnalysisStep();
  wireResults();
  wireRuns();
  health();
  try {
    const [schema] = await Promise.all([api('/openapi.json'), loadPlants('wood-berry')]);
    setSchema(schema);
    renderAnalysisOptions();
  } catch (e) {
    showError($('#app-error'), e, 'The dashboard could not start');
    return;
  }
  updateDataCurrent();
  refreshRunsSoon();
  const wanted = () => /analysis=([\w-]+)/.exec(location.hash)?.[1];
  const wantedSimulation = () => /simulation=([\w-]+)/.exec(location.hash)?.[1];
  if (wanted()) openAnalysis(wanted());
  else if (wantedSimulation()) resumeSimulation(wantedSimulation());
  // A run's link (from the past runs, a bookmark or another person) opens it in place.
  window.addEventListener('hashchange', () => {
    if (wanted() && wanted() !== state.result?.job.id) openAnalysis(wanted());
    else if (wantedSimulation() && wantedSimulation() !== state.datasetSim?.id) resumeSimulation(wantedSimulation());
  });
  document.body.dataset.ready = 'true';
}

start();
