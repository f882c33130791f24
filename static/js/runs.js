// @ts-check
// Past runs: the analyses and simulations the server keeps, listed again whenever a job is
// submitted or finishes, and refreshed while any is still running. One list request per kind
// says what each job was (its request) and found (`flagged`, or its error).

import { DONE_STATES, api } from './api.js';
import { openAnalysis } from './analysis-step.js';
import { $, el, setStatus } from './dom.js';
import { clearError, showError } from './feedback.js';
import { fmtTime } from './format.js';
import { describeMismatches } from './models.js';
import { setDataset, subscribe } from './state.js';

let runsTimer = 0;
export function refreshRunsSoon() {
  clearTimeout(runsTimer);
  runsTimer = setTimeout(() => refreshRuns().catch((e) => showError($('#runs-error'), e, 'Could not list the runs')), 200);
}

const STATUS_MARK = { queued: '… queued', running: '▶ running', succeeded: '✓ succeeded', failed: '✗ failed' };

/** @typedef {import('./types.js').JobSummary} JobSummary */

/** A plant or model as a request names it: a preset or stored plant's name, or inline. */
const modelLabel = (ref, inline) => (typeof ref === 'string' ? ref : ref ? inline : '—');

/** @param {JobSummary} job @returns {string} */
function flaggedSummary(job) {
  if (job.status === 'failed') return `✗ ${job.error?.message || 'failed'}`;
  if (job.status !== 'succeeded') return STATUS_MARK[job.status] || job.status;
  const flagged = job.flagged || [];
  return flagged.length ? `⚠ ${flagged.join(', ')}` : '✓ none flagged';
}

/** When a job was made, with its id beneath for reference. */
const whenCell = (job) => el('td', { class: 'text' }, fmtTime(job.created_at), el('br'), el('code', { class: 'small', text: job.id }));

/**
 * @param {'simulations' | 'analyses'} kind @param {JobSummary[]} items
 * @param {Map<string, any>} datasets DatasetMeta by id @returns {HTMLElement}
 */
function runsTable(kind, items, datasets) {
  if (!items.length) return el('p', { class: 'hint', text: 'None yet.' });
  const analyses = kind === 'analyses';
  const headings = analyses ? ['Created', 'Data', 'Model', 'Flagged', ''] : ['Created', 'Name', 'Plant', 'Mismatch injected', 'Status', ''];
  const dataName = (id) => {
    const meta = datasets.get(id);
    return meta ? `${meta.name || meta.id} (${meta.source}, ${meta.n_samples} samples)` : id || '—';
  };
  return el('table', { class: 'data', dataset: { runs: kind } },
    el('thead', {}, el('tr', {}, headings.map((h) => el('th', { scope: 'col', text: h })))),
    el('tbody', {}, items.map((job) => {
      const request = job.request;
      const cells = analyses
        ? [dataName(job.dataset_id), modelLabel(request?.model, 'entered model'), flaggedSummary(job)]
        : [request?.name || '—', modelLabel(request?.plant, 'entered plant') + (request?.model ? `, model ${modelLabel(request.model, 'entered')}` : ''),
          request ? describeMismatches(request) : '—', STATUS_MARK[job.status] || job.status];
      return el('tr', { dataset: { id: job.id } }, whenCell(job), cells.map((text) => el('td', { class: 'text', text })),
        el('td', {}, el('button', {
          type: 'button', class: 'secondary', text: analyses ? 'Open' : 'Use its data',
          'aria-label': `${analyses ? 'Open analysis' : 'Use the data of simulation'} ${job.id}`,
          disabled: !analyses && job.status !== 'succeeded' ? true : null,
          onclick: () => (analyses ? openAnalysis(job.id) : useSimulation(job.id)),
        })));
    })));
}

async function refreshRuns() {
  clearError($('#runs-error'));
  const [analyses, simulations, datasets] = await Promise.all([
    api('/analyses?limit=50'), api('/simulations?limit=50'), api('/datasets?limit=200'),
  ]);
  const byId = new Map(datasets.items.map((d) => [d.id, d]));
  $('#runs-analyses').replaceChildren(runsTable('analyses', analyses.items, byId));
  $('#runs-simulations').replaceChildren(runsTable('simulations', simulations.items, byId));
  const active = [...analyses.items, ...simulations.items].filter((j) => !DONE_STATES.has(j.status)).length;
  setStatus($('#runs-status'), `${analyses.total} analyses, ${simulations.total} simulations stored${active ? `; ${active} still running (refreshing)` : ''}.`);
  if (active) {
    clearTimeout(runsTimer);
    runsTimer = setTimeout(refreshRunsSoon, 2000);
  }
}

/** @param {string} id */
async function useSimulation(id) {
  try {
    const sim = await api(`/simulations/${encodeURIComponent(id)}`);
    const meta = await api(`/datasets/${encodeURIComponent(sim.dataset_id)}`);
    setDataset(meta, sim);
    $('#step-analyse').scrollIntoView({ block: 'start' });
  } catch (e) {
    showError($('#runs-error'), e, `Simulation ${id}`);
  }
}

export function wireRuns() {
  subscribe('jobs', refreshRunsSoon);
  $('#runs-refresh').addEventListener('click', refreshRunsSoon);
}
