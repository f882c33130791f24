// @ts-check
// The JSON API: one fetch wrapper that turns every failure into an ApiError carrying the
// service's code, message and field, and the polling of jobs until they are done.

export const API = '/api/v1';
export const DONE_STATES = new Set(['succeeded', 'failed']);

export class ApiError extends Error {
  /**
   * @param {number} status the HTTP status, 0 where the page found the problem itself
   * @param {string} code @param {string} message @param {string | null | undefined} field
   */
  constructor(status, code, message, field) {
    super(message);
    this.status = status;
    this.code = code;
    this.field = field || null;
    /** The field as the page names it, when the page knows it. @type {string | null} */
    this.label = null;
  }
}

const sleep = (/** @type {number} */ ms) => new Promise((resolve) => setTimeout(resolve, ms));

/**
 * @param {string} path under /api/v1, or /healthz and /openapi.json
 * @param {{ method?: string, json?: unknown, body?: BodyInit, text?: boolean }} [options]
 * @returns {Promise<any>} the answer's JSON (or text), null for 204
 */
export async function api(path, { method = 'GET', json, body, text = false } = {}) {
  /** @type {Record<string, string>} */
  const headers = {};
  if (json !== undefined) {
    headers['content-type'] = 'application/json';
    body = JSON.stringify(json);
  }
  const token = sessionStorage.getItem('mpmscope-token');
  if (token && method !== 'GET') headers.authorization = `Bearer ${token}`;
  // The service takes a multipart upload only with a header that no other site's form can add.
  if (method !== 'GET') headers['x-requested-with'] = 'mpmscope';
  const url = path.startsWith('/api/') || path.startsWith('/healthz') || path.startsWith('/openapi') ? path : API + path;
  let response;
  try {
    response = await fetch(url, { method, headers, body });
  } catch (e) {
    throw new ApiError(0, 'network_error', `The service did not answer (${e.message}). Is it running?`, null);
  }
  if (!response.ok) {
    let detail = null;
    try {
      detail = (await response.json()).error;
    } catch {
      detail = null;
    }
    throw new ApiError(response.status, detail?.code ?? `http_${response.status}`,
      detail?.message ?? `${response.status} ${response.statusText}`, detail?.field ?? null);
  }
  if (response.status === 204) return null;
  return text ? response.text() : response.json();
}

/**
 * The error a failed job carries, as an ApiError.
 * @param {import('./types.js').Job} job @param {string} kind
 */
export function jobFailure(job, kind) {
  const e = job.error || { code: '', message: '', field: null };
  return new ApiError(0, e.code || 'job_failed', e.message || `the ${kind} job failed`, e.field);
}

/**
 * Polls a job until it is done; `onProgress(job)` sees every state. Fails with the job's error.
 * @param {'simulations' | 'analyses'} kind @param {string} id
 * @param {(job: import('./types.js').Job) => void} [onProgress]
 * @returns {Promise<import('./types.js').Job>}
 */
export async function waitForJob(kind, id, onProgress) {
  let delay = 150;
  for (;;) {
    const job = await api(`/${kind}/${encodeURIComponent(id)}`);
    onProgress?.(job);
    if (DONE_STATES.has(job.status)) {
      if (job.status === 'failed') throw jobFailure(job, kind);
      return job;
    }
    await sleep(delay);
    // A poll is a small read; a long job's end noticed a second late is a second lost.
    delay = Math.min(delay * 1.5, 400);
  }
}

/** The one record kept: the dataset last read whole, as its fetch. */
let kept = { id: '', series: /** @type {Promise<any> | null} */ (null) };

/**
 * The whole record of dataset `id` (its DatasetJson). The upload's look at the data and the
 * results of its analysis read the same record, which for 10^6 samples is over 100 MB of
 * JSON: it is fetched once. Stored datasets never change; a failed fetch is not kept.
 * @param {string} id @returns {Promise<any>}
 */
export function datasetSeries(id) {
  if (kept.id !== id || !kept.series) {
    const series = api(`/datasets/${encodeURIComponent(id)}/json`);
    kept = { id, series };
    series.catch(() => {
      if (kept.series === series) kept = { id: '', series: null };
    });
  }
  return kept.series;
}
