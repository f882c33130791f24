// @ts-check
// Past runs: the analyses and simulations the server keeps, listed again whenever a job is
// submitted or finishes, and refreshed while any is still running.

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

// A finished job never changes: its view (request, report) is fetched once.
const finishedViews = new Map();

/**
 * The full view of each listed job, or null where it could not be read (deleted meanwhile).
 * @param {'simulations' | 'analyses'} kind @param {any[]} items JobSummary rows @returns {Promise<(import('./types.js').Job | null)[]>}
 */
async function viewsOf(kind, items) {
  return Promise.all(items.map(async (job) => {
    if (finishedViews.has(job.id)) return finishedViews.get(job.id);
    try {
      const view = await api(`/${kind}/${encodeURIComponent(job.id)}`);
      if (DONE_STATES.has(view.status)) finishedViews.set(job.id, view);
      return view;
    } catch {
      return null;
    }
  }));
}

/** A plant or model as a request names it: a preset or stored plant's name, or inline. */
const modelLabel = (ref, inline) => (typeof ref === 'string' ? ref : ref ? inline : '—');

/** @param {import('./types.js').Job | null} view @returns {string} */
function flaggedSummary(view) {
  if (!view) return '—';
  if (view.status === 'failed') return `✗ ${view.error?.message || 'failed'}`;
  if (view.status !== 'succeeded') return STATUS_MARK[view.status] || view.status;
  const flagged = view.report?.flagged || [];
  return flagged.length ? `⚠ ${flagged.join(', ')}` : '✓ none flagged';
}

/** When a job was made, with its id beneath for reference. */
const whenCell = (job) => el('td', { class: 'text' }, fmtTime(job.created_at), el('br'), el('code', { class: 'small', text: job.id }));

/**
 * @param {'simulations' | 'analyses'} kind @param {any[]} items @param {(import('./types.js').Job | null)[]} views
 * @param {Map<string, any>} datasets DatasetMeta by id @returns {HTMLElement}
 */
function runsTable(kind, items, views, datasets) {
  if (!items.length) return el('p', { class: 'hint', text: 'None yet.' });
  const analyses = kind === 'analyses';
  const headings = analyses ? ['Created', 'Data', 'Model', 'Flagged', ''] : ['Created', 'Name', 'Plant', 'Mismatch injected', 'Status', ''];
  const dataName = (id) => {
    const meta = datasets.get(id);
    return meta ? `${meta.name || meta.id} (${meta.source}, ${meta.n_samples} samples)` : id || '—';
  };
  return el('table', { class: 'data', dataset: { runs: kind } },
    el('thead', {}, el('tr', {}, headings.map((h) => el('th', { scope: 'col', text: h })))),
    el('tbody', {}, items.map((job, k) => {
      const request = views[k]?.request;
      const cells = analyses
        ? [dataName(job.dataset_id), modelLabel(request?.model, 'entered model'), flaggedSummary(views[k] ?? job)]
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
  const [analysisViews, simulationViews] = await Promise.all([viewsOf('analyses', analyses.items), viewsOf('simulations', simulations.items)]);
  const byId = new Map(datasets.items.map((d) => [d.id, d]));
  $('#runs-analyses').replaceChildren(runsTable('analyses', analyses.items, analysisViews, byId));
  $('#runs-simulations').replaceChildren(runsTable('simulations', simulations.items, simulationViews, byId));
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
