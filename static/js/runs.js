// @ts-check
// Past runs: the analyses and simulations the server keeps, listed again whenever a job is
// submitted or finishes, and refreshed while any is still running. One list request per kind
// says what each job was (its request) and found (`flagged` and each submodel's verdict, or
// its error). An analysis that re-runs another's extended model (`parent_id`) is listed under
// it; every run has its address (`#analysis=…`, `#simulation=…`), and a filter and a delete.

import { DONE_STATES, api } from './api.js';
import { openAnalysis } from './analysis-step.js';
import { resumeSimulation } from './data-step.js';
import { $, $$, el, setStatus } from './dom.js';
import { clearError, showError } from './feedback.js';
import { fmtTime } from './format.js';
import { describeMismatches, parseSubName, subName } from './models.js';
import { subscribe } from './state.js';

let runsTimer = 0;
export function refreshRunsSoon() {
  clearTimeout(runsTimer);
  runsTimer = setTimeout(() => refreshRuns().catch((e) => showError($('#runs-error'), e, 'Could not list the runs')), 200);
}

const STATUS_MARK = { queued: '… queued', running: '▶ running', succeeded: '✓ succeeded', failed: '✗ failed' };

/** @typedef {import('./types.js').JobSummary} JobSummary */
/** @typedef {{ datasets: Map<string, any>, simulations: Map<string, JobSummary>, analyses: Map<string, JobSummary> }} Known */

/** A plant or model as a request names it: a preset or stored plant's name, or inline. */
const modelLabel = (ref, inline) => (typeof ref === 'string' ? ref : ref ? inline : '—');

// The symbols and words of the verdict grid, as the results' grid writes them.
const VERDICT_MARKS = {
  mismatch: ['⚠', 'mismatch', 'flagged'],
  consistent: ['✓', 'consistent', 'consistent'],
  cannot_tell: ['?', 'cannot tell', 'undecided'],
  no_path: ['–', 'no path', 'untested'],
};

/**
 * The ruling verdict of every submodel as a small grid: the report's `flagged` first (it may
 * come from the paper's method), each test's own verdict for the others.
 * @param {JobSummary} job @returns {HTMLElement}
 */
function verdictGrid(job) {
  if (job.status !== 'succeeded') {
    return el('span', { text: job.status === 'failed' ? `✗ ${job.error?.message || 'failed'}` : STATUS_MARK[job.status] || job.status });
  }
  const flagged = new Set(job.flagged || []);
  const verdicts = job.verdicts || {};
  const cells = [...new Set([...Object.keys(verdicts), ...flagged])].map(parseSubName).filter(Boolean);
  if (!cells.length) return el('span', { text: flagged.size ? `⚠ ${[...flagged].join(', ')}` : '✓ none flagged' });
  const p = Math.max(...cells.map(([i]) => i)) + 1;
  const m = Math.max(...cells.map(([, j]) => j)) + 1;
  const verdictOf = (name) => (flagged.has(name) ? 'mismatch' : verdicts[name] === 'mismatch' ? 'consistent' : verdicts[name]);
  const words = [];
  const rows = Array.from({ length: p }, (_, i) => el('tr', {}, Array.from({ length: m }, (_, j) => {
    const name = subName(i, j);
    const [symbol, word, kind] = VERDICT_MARKS[verdictOf(name)] || ['·', 'not reported', 'untested'];
    words.push(`${name} ${word}`);
    return el('td', { class: kind, title: `${name}: ${word}`, dataset: { submodel: name } }, symbol);
  })));
  const summary = flagged.size ? `⚠ ${[...flagged].join(', ')}` : '✓ none flagged';
  return el('div', { class: 'mini' },
    el('table', { class: 'mini-grid', role: 'img', 'aria-label': `Verdicts: ${words.join(', ')}` }, el('tbody', {}, rows)),
    el('span', { class: 'small', text: summary }));
}

/** @param {string} id @param {string} text */
const analysisLink = (id, text = id) => el('a', { href: `#analysis=${encodeURIComponent(id)}`, text });

/**
 * What the run is called: its own name, else its data's, else the simulation's that made them.
 * @param {JobSummary} job @param {Known} known
 */
function runName(job, known) {
  const meta = known.datasets.get(job.dataset_id);
  const sim = meta?.simulation_id ? known.simulations.get(meta.simulation_id) : null;
  return job.request?.name || meta?.name || sim?.request?.name || '';
}

/** @param {JobSummary} job @param {Known} known @returns {string} */
function injectedText(job, known) {
  const meta = known.datasets.get(job.dataset_id);
  if (!meta) return job.dataset_id ? `data ${job.dataset_id} (deleted)` : '—';
  if (meta.source !== 'simulation') return `${meta.source} data: nothing injected, the plant is unknown`;
  const sim = known.simulations.get(meta.simulation_id);
  if (!sim) return `simulated by ${meta.simulation_id}`;
  // A re-run simulates its parent's true plant, mismatch included, under the extended model:
  // its request injects nothing, yet the mismatch is still in the plant.
  const parent = known.analyses.get(job.request?.parent_id);
  if (parent && sim.request?.model && !sim.request.mismatches?.length) return `${injectedText(parent, known)}, in the plant its parent simulated`;
  return describeMismatches(sim.request);
}

/**
 * @param {'analysis' | 'simulation'} kind @param {JobSummary} job
 * @returns {HTMLElement}
 */
function deleteButton(kind, job) {
  const label = `${kind} ${job.id}`;
  return el('button', {
    type: 'button', class: 'secondary', text: 'Delete', 'aria-label': `Delete ${label}`, dataset: { delete: job.id },
    disabled: DONE_STATES.has(job.status) ? null : true,
    onclick: async () => {
      const what = kind === 'analysis' ? 'Its report is removed; its data stay.' : 'Its data stay, as a stored dataset.';
      if (!window.confirm(`Delete ${label}? ${what}`)) return;
      try {
        await api(`/${kind === 'analysis' ? 'analyses' : 'simulations'}/${encodeURIComponent(job.id)}`, { method: 'DELETE' });
        refreshRunsSoon();
      } catch (e) {
        showError($('#runs-error'), e, `Could not delete ${label}`);
      }
    },
  });
}

/**
 * One analysis and, beneath it, its re-runs: each row names the run, links its parent and
 * children, and says what it found.
 * @param {JobSummary} job @param {Known} known @param {Map<string, JobSummary[]>} children @param {number} depth
 * @returns {HTMLElement[]}
 */
function analysisRows(job, known, children, depth) {
  const parentId = job.request?.parent_id;
  const parent = parentId ? known.analyses.get(parentId) : null;
  const kids = children.get(job.id) || [];
  const name = runName(job, known);
  const run = el('td', { class: 'text' },
    depth ? el('span', { class: 'child-mark', 'aria-hidden': 'true', text: `${'↳ '.repeat(depth)}` }) : null,
    el('strong', { text: name || 'unnamed run' }), el('br'),
    analysisLink(job.id), ' · ', el('span', { class: 'small', text: fmtTime(job.created_at) }),
    parentId ? el('span', { class: 'small lineage', dataset: { parent: parentId } }, el('br'), 're-run of ',
      analysisLink(parentId, parent ? runName(parent, known) || parentId : `${parentId}${known.analyses.size ? ' (not listed)' : ''}`),
      ' with its extended model') : null);
  const rerunsCell = el('td', { class: 'text', dataset: { children: kids.map((k) => k.id).join(' ') } },
    kids.length ? kids.map((k, n) => [n ? ', ' : '', analysisLink(k.id)]) : '—');
  const row = el('tr', { dataset: { id: job.id, depth: String(depth) }, class: depth ? 'child' : null },
    run,
    el('td', { class: 'text', text: `${modelLabel(job.request?.model, 'entered model')}${typeof job.request?.model === 'object' && parentId ? ' (extended)' : ''}` }),
    el('td', { class: 'text', text: injectedText(job, known) }),
    el('td', { class: 'text' }, verdictGrid(job)),
    rerunsCell,
    el('td', { class: 'text' }, el('button', {
      type: 'button', class: 'secondary', text: 'Open', 'aria-label': `Open analysis ${job.id}`, onclick: () => openAnalysis(job.id),
    }), ' ', deleteButton('analysis', job)));
  return [row, ...kids.flatMap((kid) => analysisRows(kid, known, children, depth + 1))];
}

/** @param {JobSummary[]} items @param {Known} known @returns {HTMLElement} */
function analysesTable(items, known) {
  if (!items.length) return el('p', { class: 'hint', text: 'None yet.' });
  // A re-run is listed under its parent when the parent is listed too; the rest are roots.
  const children = new Map();
  for (const job of items) {
    const parent = job.request?.parent_id;
    if (parent && known.analyses.has(parent)) children.set(parent, [...(children.get(parent) || []), job]);
  }
  const roots = items.filter((job) => !known.analyses.has(job.request?.parent_id));
  return el('table', { class: 'data', dataset: { runs: 'analyses' } },
    el('caption', { text: 'Newest first; a re-run with an extended model sits under the run it extends (↳)' }),
    el('thead', {}, el('tr', {}, ['Run', 'Model', 'Mismatch injected', 'Verdicts', 'Re-runs', ''].map((h) => el('th', { scope: 'col', text: h })))),
    el('tbody', {}, roots.flatMap((job) => analysisRows(job, known, children, 0))));
}

/**
 * What a simulation injected: its mismatches, or, for one given a plant and a controller's
 * model apart (a re-run), that the two differ as entered.
 * @param {any} request @returns {string}
 */
function simulationMismatch(request) {
  if (!request) return '—';
  if (request.model && !request.mismatches?.length) return "none added: the plant and the controller's model are given apart";
  return describeMismatches(request);
}

/** @param {JobSummary[]} items @returns {HTMLElement} */
function simulationsTable(items) {
  if (!items.length) return el('p', { class: 'hint', text: 'None yet.' });
  return el('table', { class: 'data', dataset: { runs: 'simulations' } },
    el('thead', {}, el('tr', {}, ['Run', 'Plant', 'Mismatch injected', 'Status', ''].map((h) => el('th', { scope: 'col', text: h })))),
    el('tbody', {}, items.map((job) => {
      const request = job.request;
      const done = job.status === 'succeeded';
      return el('tr', { dataset: { id: job.id } },
        el('td', { class: 'text' }, el('strong', { text: request?.name || 'unnamed run' }), el('br'),
          el('a', { href: `#simulation=${encodeURIComponent(job.id)}`, text: job.id }), ' · ', el('span', { class: 'small', text: fmtTime(job.created_at) })),
        el('td', { class: 'text', text: modelLabel(request?.plant, 'entered plant') + (request?.model ? `, model ${modelLabel(request.model, 'entered')}` : '') }),
        el('td', { class: 'text', text: simulationMismatch(request) }),
        el('td', { class: 'text', text: STATUS_MARK[job.status] || job.status }),
        el('td', { class: 'text' }, el('button', {
          type: 'button', class: 'secondary', text: 'Use its data', 'aria-label': `Use the data of simulation ${job.id}`,
          disabled: done ? null : true, onclick: () => useSimulation(job.id),
        }), ' ', deleteButton('simulation', job)));
    })));
}

/** Shows only the rows whose text holds every word of the filter box. */
function applyFilter() {
  const words = $('#runs-filter').value.toLowerCase().split(/\s+/).filter(Boolean);
  const rows = $$('#runs tr[data-id]');
  let shown = 0;
  for (const row of rows) {
    const text = row.textContent.toLowerCase();
    row.hidden = !words.every((w) => text.includes(w));
    if (!row.hidden) shown++;
  }
  setStatus($('#runs-filter-status'), words.length ? `${shown} of ${rows.length} runs match.` : '');
}

async function refreshRuns() {
  clearError($('#runs-error'));
  const [analyses, simulations, datasets] = await Promise.all([
    api('/analyses?limit=50'), api('/simulations?limit=50'), api('/datasets?limit=200'),
  ]);
  /** @type {Known} */
  const known = {
    datasets: new Map(datasets.items.map((d) => [d.id, d])),
    simulations: new Map(simulations.items.map((s) => [s.id, s])),
    analyses: new Map(analyses.items.map((a) => [a.id, a])),
  };
  $('#runs-analyses').replaceChildren(analysesTable(analyses.items, known));
  $('#runs-simulations').replaceChildren(simulationsTable(simulations.items));
  applyFilter();
  const active = [...analyses.items, ...simulations.items].filter((j) => !DONE_STATES.has(j.status)).length;
  setStatus($('#runs-status'), `${analyses.total} analyses, ${simulations.total} simulations stored${active ? `; ${active} still running (refreshing)` : ''}.`);
  if (active) {
    clearTimeout(runsTimer);
    runsTimer = setTimeout(refreshRunsSoon, 2000);
  }
}

/** @param {string} id */
/**
 * Steps 1 and 2 take the simulation's model, settings and data, as its address does.
 * @param {string} id
 */
async function useSimulation(id) {
  history.replaceState(null, '', `#simulation=${encodeURIComponent(id)}`);
  await resumeSimulation(id);
  $('#step-data').scrollIntoView({ block: 'start' });
}

export function wireRuns() {
  subscribe('jobs', refreshRunsSoon);
  $('#runs-refresh').addEventListener('click', refreshRunsSoon);
  $('#runs-filter').addEventListener('input', applyFilter);
}
