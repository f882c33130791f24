// @ts-check
// A first look at the data to analyse, as soon as they are chosen (simulated, uploaded or
// stored): the first rows, each column's recorded samples, minimum, maximum and mean, and a
// small plot of the outputs and inputs. The service thins the plot, so that a record of 10^6
// samples costs the page no more than one of 2000.

import { api } from './api.js';
import { $, el } from './dom.js';
import { clearError, showError } from './feedback.js';
import { fmt } from './format.js';
import { columnLabel, unitsFor } from './models.js';
import { drawPreview } from './plots.js';
import { state, subscribe } from './state.js';

const PREVIEW_ROWS = 8;
const PREVIEW_POINTS = 600;

/** The preview last asked for: an older answer arriving late must not replace a newer one. */
let wanted = '';
/** The preview shown, drawn again in the words and units of a model chosen after it. */
let shown = null;

/** @param {{ dataset: any }} change */
async function showPreview({ dataset }) {
  const box = $('#data-preview');
  // Until the new answer comes, the old preview would pass for the new data's.
  box.hidden = true;
  shown = null;
  clearError($('#data-preview-error'));
  wanted = dataset?.id || '';
  if (!dataset) return;
  let preview;
  try {
    preview = await api(`/datasets/${encodeURIComponent(dataset.id)}/preview?rows=${PREVIEW_ROWS}&points=${PREVIEW_POINTS}`);
  } catch (e) {
    if (wanted === dataset.id) showError($('#data-preview-error'), e, 'Could not preview the data');
    return;
  }
  if (wanted !== dataset.id) return;
  shown = preview;
  renderPreview(preview);
}

/** @param {any} preview the DatasetPreview */
function renderPreview(preview) {
  const box = $('#data-preview');
  const model = state.model;
  const u = unitsFor(model);
  const labels = preview.columns.map((name) => columnLabel(model, name, u));
  const head = (first) => el('thead', {}, el('tr', {}, first, labels.map((label, k) => el('th', { scope: 'col', dataset: { column: preview.columns[k] }, text: label }))));
  const first = el('table', { class: 'data', dataset: { table: 'preview-rows' } },
    el('caption', { text: `The first ${preview.rows.length} of ${preview.n_samples} samples (empty: a missing sample)` }),
    head(null),
    el('tbody', {}, preview.rows.map((row) => el('tr', {}, row.map((v) => el('td', { text: v === null ? '' : fmt(v, 6) }))))));
  const stats = [['count', 'recorded samples'], ['min', 'minimum'], ['max', 'maximum'], ['mean', 'mean']];
  const summary = el('table', { class: 'data', dataset: { table: 'preview-summary' } },
    el('caption', { text: 'Each column over the whole record: its recorded samples, minimum, maximum and mean' }),
    head(el('th', { scope: 'col', text: '' })),
    el('tbody', {}, stats.map(([key, word]) => el('tr', { dataset: { stat: key } }, el('th', { scope: 'row', text: word }),
      preview.summary.map((s) => el('td', { text: key === 'count' ? String(s.count) : fmt(s[key], 5) }))))));
  const stride = preview.plot.stride > 1 ? ` (one sample in ${preview.plot.stride})` : '';
  const plots = el('div', { class: 'preview-plots' });
  box.replaceChildren(
    el('h3', { id: 'h-data-preview', text: 'A first look at the data' }),
    el('div', { class: 'scroll-x' }, first),
    el('div', { class: 'scroll-x' }, summary),
    el('p', { class: 'hint', text: `Outputs and inputs over the whole record${stride}.` }),
    plots);
  clearError($('#data-preview-error'));
  box.dataset.datasetId = preview.id;
  box.hidden = false;
  drawPreview(plots, model, preview.plot, u, preview.columns[0] === 't' ? `time (${u.time})` : 'sample k');
}

export function wirePreview() {
  subscribe('dataset', (change) => {
    showPreview(change).catch((e) => showError($('#data-preview-error'), e, 'Could not preview the data'));
  });
  subscribe('model', () => {
    try {
      if (shown) renderPreview(shown);
    } catch (e) {
      showError($('#data-preview-error'), e, 'Could not preview the data');
    }
  });
}
