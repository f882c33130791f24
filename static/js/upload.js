// @ts-check
// Step 2 from a file: a CSV of recorded closed-loop samples, checked for what it cannot be
// before it is sent, mapped when its columns have other names than the service's, then shown
// as the analysis will read it against the model of step 1.

import { ApiError, api, plotSource } from './api.js';
import { $, $$, el, setStatus } from './dom.js';
import { clearError, labelOf, showError } from './feedback.js';
import { fmt } from './format.js';
import { dims, inputName, outputName, unitsFor } from './models.js';
import { CHART_POINTS, drawPreparation } from './plots.js';
import { jobsChanged, setCsvFile, setDataset, state } from './state.js';

const STANDARD_COLUMN = /^(r|u|y|ym)\d+$|^(k|t)$/;

/** @param {File | null | undefined} file */
async function chooseCsv(file) {
  clearError($('#csv-error'));
  setCsvFile(file);
  $('#csv-upload').disabled = !file;
  $('#csv-mapping').hidden = true;
  if (!file) {
    setStatus($('#csv-file-info'), '');
    return;
  }
  const head = await file.slice(0, 65536).text();
  const lines = head.split(/\r?\n/).filter((line) => line.trim() !== '');
  const columns = (lines[0] ?? '').split(',').map((c) => c.trim().replace(/^"(.*)"$/, '$1')).filter((c) => c !== '');
  const size = `${file.name}, ${fmt(file.size / 1024, 3)} kB`;
  const refusal = notSamplesReason(head, lines, columns);
  if (refusal) {
    setCsvFile(null);
    $('#csv-upload').disabled = true;
    setStatus($('#csv-file-info'), size);
    showError($('#csv-error'), new ApiError(0, 'not_csv', `${file.name} is not a dataset CSV: ${refusal}`, 'file'));
    return;
  }
  setStatus($('#csv-file-info'), `${size}; columns: ${columns.join(', ')}`);
  const standard = columns.length > 0 && columns.every((c) => STANDARD_COLUMN.test(c));
  if (!standard && columns.length) renderMapping(columns);
}

/**
 * Why a file whose first 64 KiB are `head` cannot be closed-loop samples, or null: a binary
 * file, a header of fewer than the three columns (setpoint, input, output) every dataset has,
 * or no number in its first rows (prose with commas in it).
 * @param {string} head @param {string[]} lines @param {string[]} columns @returns {string | null}
 */
function notSamplesReason(head, lines, columns) {
  if (head.includes('\u0000')) return 'it is not text.';
  if (!lines.length) return 'it is empty.';
  if (columns.length === 1 && lines[0].includes(';')) return 'its columns are separated by semicolons; the service reads commas.';
  if (columns.length < 3) {
    return `its first line has ${columns.length === 1 ? 'no comma' : `${columns.length} columns`}; a dataset names at least a setpoint, an input and an output column, separated by commas.`;
  }
  const rows = lines.slice(1, 6);
  if (!rows.length) return 'it has a header but no rows of samples.';
  const isNumber = (cell) => cell.trim() !== '' && Number.isFinite(Number(cell.trim()));
  if (!rows.some((row) => row.split(',').some(isNumber))) return 'its first rows hold no numbers: this reads as text, not samples.';
  return null;
}

/** @param {string[]} columns */
function renderMapping(columns) {
  const model = state.model;
  const { p, m } = dims(model);
  const select = (id, label, optional) => el('label', {}, label, el('select', { id, dataset: { optional: optional ? '1' : '' } },
    el('option', { value: '', text: optional ? '— none —' : '— choose —' }),
    columns.map((c) => el('option', { value: c, text: c }))));
  const fields = [
    Array.from({ length: p }, (_, i) => select(`map-r-${i + 1}`, `setpoint of ${outputName(model, i)}`)),
    Array.from({ length: m }, (_, j) => select(`map-u-${j + 1}`, `input ${inputName(model, j)}`)),
    Array.from({ length: p }, (_, i) => select(`map-y-${i + 1}`, `output ${outputName(model, i)}`)),
    Array.from({ length: p }, (_, i) => select(`map-ym-${i + 1}`, `model prediction of ${outputName(model, i)}`, true)),
    select('map-time', 'time or sample index', true),
  ];
  $('#csv-mapping-fields').replaceChildren(...fields.flat());
  // Preselect exact, case-insensitive name matches.
  const guess = (id, names) => {
    const found = columns.find((c) => names.some((n) => n.toLowerCase() === c.toLowerCase()));
    if (found) $(`#${id}`).value = found;
  };
  for (let i = 0; i < p; i++) {
    const out = outputName(model, i);
    guess(`map-r-${i + 1}`, [`r${i + 1}`, `sp${i + 1}`, `sp_${i + 1}`, `setpoint${i + 1}`, `${out}_sp`, `${out}sp`, `sp_${out}`, `${out}_setpoint`]);
    guess(`map-y-${i + 1}`, [`y${i + 1}`, out]);
    guess(`map-ym-${i + 1}`, [`ym${i + 1}`, `${out}_model`]);
  }
  for (let j = 0; j < m; j++) guess(`map-u-${j + 1}`, [`u${j + 1}`, inputName(model, j)]);
  guess('map-time', ['t', 'k', 'time']);
  $('#csv-mapping').hidden = false;
}

/** @returns {Record<string, string | string[]> | null} */
function collectMapping() {
  if ($('#csv-mapping').hidden) return null;
  const { p, m } = dims(state.model);
  const pick = (prefix, n, optional) => {
    const values = Array.from({ length: n }, (_, k) => $(`#map-${prefix}-${k + 1}`));
    if (optional && values.every((s) => !s.value)) return [];
    const missing = values.find((s) => !s.value);
    if (missing) {
      missing.classList.add('invalid');
      missing.focus();
      const error = new ApiError(0, 'missing_column', `choose which column of the file holds the ${labelOf(missing)}`, missing.id);
      error.label = labelOf(missing);
      throw error;
    }
    return values.map((s) => s.value);
  };
  const mapping = { r: pick('r', p), u: pick('u', m), y: pick('y', p) };
  const ym = pick('ym', p, true);
  if (ym.length) mapping.ym = ym;
  const time = $('#map-time').value;
  if (time) mapping.time = time;
  return mapping;
}

async function uploadCsv() {
  const box = $('#csv-error');
  clearError(box);
  $$('#csv-mapping .invalid').forEach((n) => n.classList.remove('invalid'));
  const file = state.csvFile;
  if (!file) return;
  let mapping;
  try {
    mapping = collectMapping();
  } catch (e) {
    showError(box, e, `${file.name} is not uploaded yet`);
    return;
  }
  const form = new FormData();
  form.append('file', file, file.name);
  if (mapping) form.append('columns', JSON.stringify(mapping));
  try {
    const name = $('#csv-name').value.trim();
    if (name) form.append('name', name);
    $('#csv-upload').disabled = true;
    setStatus($('#csv-status'), 'Uploading…');
    const meta = await api('/datasets', { method: 'POST', body: form });
    setDataset(meta, null);
    setStatus($('#csv-status'), `Stored as ${meta.id}.`);
    jobsChanged();
    await showPreparation(meta);
  } catch (e) {
    setStatus($('#csv-status'), '');
    showError(box, e, `The file ${file.name} was not accepted`);
  } finally {
    $('#csv-upload').disabled = !state.csvFile;
  }
}

// What the analysis will make of uploaded data, before it runs: sample time, units and
// operating point, gaps, and the data themselves (missing samples show as breaks).
/** @param {any} meta the DatasetMeta */
async function showPreparation(meta) {
  const box = $('#csv-preparation');
  box.hidden = true;
  if (!state.modelRef || !state.model) return;
  const id = encodeURIComponent(meta.id);
  let prep, plot;
  try {
    [prep, plot] = await Promise.all([
      api(`/datasets/${id}/preparation`, { method: 'POST', json: { model: state.modelRef } }),
      plotSource(meta.id, CHART_POINTS),
    ]);
  } catch (e) {
    showError($('#csv-error'), e, 'The analysis could not read these data against the model above');
    return;
  }
  const unit = prep.channels.time_unit || 'time units';
  const st = prep.sample_time;
  const point = prep.operating_point;
  const gaps = prep.gaps;
  const channelList = (list, values) => list.map((c, k) => `${c.name} ${fmt(values[k], 5)}${c.unit ? ` ${c.unit}` : ''}`).join(', ');
  const facts = [
    `Sample time: ${fmt(st.data, 5)} ${unit} (${st.time_column === 'index' ? 'a sample index: the model\'s' : `from the ${st.time_column} column`})${st.model_resampled ? `; the model (ts ${fmt(st.model, 5)}) will be discretised at it` : ''}.`,
    point.inputs
      ? `Operating point (${point.source}): inputs ${channelList(prep.channels.inputs, point.inputs)}; outputs ${channelList(prep.channels.outputs, point.outputs)}.`
      : 'Read as deviation variables: no operating point subtracted.',
    `Why: ${point.reason}.`,
    `Missing samples: ${gaps.n_excluded} of ${gaps.n_samples} (${fmt(100 * gaps.share, 3)} %)${gaps.runs.length ? ` in ${gaps.runs.length} runs; no fit reads them and the filters restart after each gap` : ''}.`,
    ...point.notes,
  ];
  $('#prep-facts').replaceChildren(...facts.map((text) => el('li', { text })));
  box.hidden = false;
  const timeLabel = `time (${st.time_column === 'timestamp' ? 's since 1970' : unit})`;
  drawPreparation($('#prep-plots'), state.model, plot, unitsFor(state.model), timeLabel);
}

function setupDropZone() {
  const zone = $('#drop-zone');
  zone.addEventListener('dragover', (e) => {
    e.preventDefault();
    zone.classList.add('over');
  });
  zone.addEventListener('dragleave', () => zone.classList.remove('over'));
  zone.addEventListener('drop', (e) => {
    e.preventDefault();
    zone.classList.remove('over');
    const file = e.dataTransfer?.files?.[0];
    if (file) chooseCsv(file).catch((err) => showError($('#csv-error'), err, 'Could not read the file'));
  });
  $('#csv-file').addEventListener('change', (e) => {
    chooseCsv(e.target.files[0]).catch((err) => showError($('#csv-error'), err, 'Could not read the file'));
  });
}

export function wireUpload() {
  setupDropZone();
  $('#csv-upload').addEventListener('click', uploadCsv);
}
