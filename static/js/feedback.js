// How the page answers the operator: an error shown where it happened (with the service's
// code, message and field), the invalid input marked, and a job's progress while it runs.

import { ApiError, waitForJob } from './api.js';
import { $, el, setStatus } from './dom.js';
import { isNum } from './format.js';

export function showError(box, error, context) {
  box.hidden = false;
  box.replaceChildren();
  const title = context ? `${context}: ${error.message}` : error.message;
  box.append(el('strong', { text: title }));
  if (error instanceof ApiError) {
    const bits = [];
    if (error.field) bits.push(el('span', {}, 'at ', el('span', { class: 'field', text: error.field })));
    if (error.code) bits.push(el('span', { text: ` (${error.code}${error.status ? `, HTTP ${error.status}` : ''})` }));
    box.append(el('span', {}, bits));
    if (error.status === 401) box.append(tokenForm());
  } else {
    // Not an API answer: a bug of this page. Say so rather than hide it.
    box.append(el('span', { text: ` (a fault in the dashboard: ${error.name})` }));
  }
}

export function clearError(box) {
  box.hidden = true;
  box.replaceChildren();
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

/** Marks `input` invalid, focuses it and returns the error to show. */
export function fieldProblem(input, message) {
  input.classList.add('invalid');
  input.focus();
  return new ApiError(0, 'invalid_value', message, input.id);
}

/** Polls a job with a progress bar and status text; returns the finished job. */
export async function trackJob(kind, id, progress, status, label) {
  progress.hidden = false;
  progress.value = 0;
  try {
    return await waitForJob(kind, id, (job) => {
      progress.value = isNum(job.progress) ? job.progress : 0;
      setStatus(status, `${label} ${job.id}: ${job.status}${job.status === 'running' ? ` ${Math.round(100 * (job.progress || 0))} %` : ''}…`);
    });
  } finally {
    progress.hidden = true;
  }
}
