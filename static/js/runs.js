// Past runs: the analyses and simulations the server keeps, listed again whenever a job is
// submitted or finishes, and refreshed while any is still running.

import { DONE_STATES, api } from './api.js';
import { openAnalysis } from './analysis-step.js';
import { $, el, setStatus } from './dom.js';
import { clearError, showError } from './feedback.js';
import { fmtTime } from './format.js';
import { setDataset, subscribe } from './state.js';

let runsTimer = 0;
export function refreshRunsSoon() {
  clearTimeout(runsTimer);
  runsTimer = setTimeout(() => refreshRuns().catch((e) => showError($('#runs-error'), e, 'Could not list the runs')), 200);
}

const STATUS_MARK = { queued: '… queued', running: '▶ running', succeeded: '✓ succeeded', failed: '✗ failed' };

async function refreshRuns() {
  clearError($('#runs-error'));
  const [analyses, simulations] = await Promise.all([api('/analyses?limit=50'), api('/simulations?limit=50')]);
  const table = (items, kind) => {
    if (!items.length) return el('p', { class: 'hint', text: 'None yet.' });
    return el('table', { class: 'data', dataset: { runs: kind } },
      el('thead', {}, el('tr', {}, ['Id', 'Status', 'Created', 'Dataset', ''].map((h) => el('th', { scope: 'col', text: h })))),
      el('tbody', {}, items.map((job) => el('tr', { dataset: { id: job.id } },
        el('td', { class: 'text' }, el('code', { text: job.id })),
        el('td', { class: 'text', text: `${STATUS_MARK[job.status] || job.status}${job.status === 'running' ? ` ${Math.round(100 * job.progress)} %` : ''}` }),
        el('td', { class: 'text', text: fmtTime(job.created_at) }),
        el('td', { class: 'text' }, job.dataset_id ? el('code', { text: job.dataset_id }) : '—'),
        el('td', {}, el('button', {
          type: 'button', class: 'secondary', text: kind === 'analyses' ? 'Open' : 'Use its data',
          'aria-label': `${kind === 'analyses' ? 'Open analysis' : 'Use the data of simulation'} ${job.id}`,
          disabled: kind === 'simulations' && job.status !== 'succeeded' ? true : null,
          onclick: () => (kind === 'analyses' ? openAnalysis(job.id) : useSimulation(job.id)),
        }))))));
  };
  $('#runs-analyses').replaceChildren(table(analyses.items, 'analyses'));
  $('#runs-simulations').replaceChildren(table(simulations.items, 'simulations'));
  const active = [...analyses.items, ...simulations.items].filter((j) => !DONE_STATES.has(j.status)).length;
  setStatus($('#runs-status'), `${analyses.total} analyses, ${simulations.total} simulations stored${active ? `; ${active} still running (refreshing)` : ''}.`);
  if (active) {
    clearTimeout(runsTimer);
    runsTimer = setTimeout(refreshRunsSoon, 2000);
  }
}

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
