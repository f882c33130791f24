// @ts-check
// How the page answers the operator: an error shown where it happened (with the service's
// code, message and field), the invalid input marked, and a job's progress while it runs.

import { ApiError, waitForJob } from './api.js';
import { $, el, setStatus } from './dom.js';

/**
 * Shows `error` in `box`, titled with `context`.
 * @param {HTMLElement} box @param {Error} error @param {string} [context]
 */
export function showError(box, error, context) {
  box.hidden = false;
  box.replaceChildren();
  const title = context ? `${context}: ${error.message}` : error.message;
  box.append(el('strong', { text: title }));
  if (error instanceof ApiError) {
    // The code and the field's path serve whoever reports the fault: a tooltip, not the text.
    box.title = [error.code, error.status ? `HTTP ${error.status}` : null, error.field ? `field ${error.field}` : null]
      .filter(Boolean).join(', ');
    if (error.label && !error.message.includes(error.label)) box.append(el('span', { text: `Check “${error.label}”.` }));
    if (error.status === 401) box.append(tokenForm());
  } else {
    box.removeAttribute('title');
    // Not an API answer: a bug of this page. Say so rather than hide it.
    box.append(el('span', { text: ` (a fault in the dashboard: ${error.name})` }));
  }
}

/** @param {HTMLElement} box */
export function clearError(box) {
  box.hidden = true;
  box.replaceChildren();
  box.removeAttribute('title');
}

/** What the operator reads as the name of `input`: its ARIA label or its label's text. @param {HTMLElement} input @returns {string} */
export function labelOf(input) {
  return input.getAttribute('aria-label') || input.closest('label')?.firstChild?.textContent?.trim() || '';
}

function tokenForm() {
  const input = el('input', { type: 'password', autocomplete: 'off', 'aria-label': 'Access token' });
  return el('div', { class: 'row' },
    el('label', {}, 'This server needs an access token for writes', input),
    el('button', {
      type: 'button', text: 'Use token', onclick: () => {
        sessionStorage.setItem('mpmscope-token', input.value.trim());
        setStatus($('#health'), 'Token set; try again.');
      },
    }));
}

/** Marks `input` invalid, focuses it and returns the error to show. @param {HTMLElement} input @param {string} message */
export function fieldProblem(input, message) {
  input.classList.add('invalid');
  input.focus();
  const error = new ApiError(0, 'invalid_value', message, input.id);
  error.label = labelOf(input);
  return error;
}

/** How far a running job has got, as the bar shows it and in words: a simulation by samples
 * (its progress is the share simulated), an analysis by the stage it names (AnalysisView.stage
 * in the OpenAPI document), the testing stage with the output rows done. */
/** @param {'simulations' | 'analyses'} kind @param {import('./types.js').Job} job @returns {{ value: number, max: number, text: string }} */
function progressOf(kind, job) {
  if (kind === 'simulations') {
    const n = job.request?.n_samples;
    if (!Number.isFinite(n)) return { value: job.progress, max: 1, text: 'simulating' };
    return { value: job.progress, max: 1, text: `sample ${Math.round(job.progress * n)} of ${n}` };
  }
  return { value: job.progress, max: 1, text: job.stage || 'starting' };
}

/** Polls a job with a progress bar and status text; returns the finished job. The bar is
 * indeterminate while the job waits for a worker and follows the service's progress while it
 * runs.
 * @param {'simulations' | 'analyses'} kind @param {string} id @param {HTMLProgressElement} progress
 * @param {HTMLElement} status @param {string} label @returns {Promise<import('./types.js').Job>}
 */
export async function trackJob(kind, id, progress, status, label) {
  progress.hidden = false;
  progress.removeAttribute('value');
  const describe = (job) => {
    if (job.status === 'queued') return 'waiting for a worker';
    if (job.status !== 'running') return job.status;
    const { value, max, text } = progressOf(kind, job);
    progress.max = max;
    progress.value = value;
    return text;
  };
  try {
    return await waitForJob(kind, id, (job) => setStatus(status, `${label} ${job.id}: ${describe(job)}…`));
  } finally {
    progress.hidden = true;
    progress.removeAttribute('value');
  }
}
