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
  // The first read shows where the job stands at once. The service holds each later one until
  // the job ends or the wait is over: the end is seen at once, the progress at least this often.
  for (let wait = 0; ; wait = PROGRESS_EVERY_MS) {
    const job = await api(`/${kind}/${encodeURIComponent(id)}?wait_ms=${wait}`);
    onProgress?.(job);
    if (DONE_STATES.has(job.status)) {
      if (job.status === 'failed') throw jobFailure(job, kind);
      return job;
    }
  }
}

/** How often a running job's progress is read again, at the longest. */
const PROGRESS_EVERY_MS = 400;

/**
 * A dataset as its charts draw it: `overview`, the whole record thinned to `points` points per
 * channel (a DatasetPlot), and `window(min, max)`, the samples between two times at the same
 * resolution, or null when the overview already holds every sample there. The charts of one
 * view share a zoom, so the window last asked for is asked once for all of them.
 * @param {string} id @param {number} points
 * @returns {Promise<import('./types.js').PlotSource>}
 */
export async function plotSource(id, points) {
  const path = `/datasets/${encodeURIComponent(id)}/plot?points=${points}`;
  /** @type {import('./types.js').DatasetPlot} */
  const overview = await api(path);
  let last = { key: '', reply: /** @type {Promise<import('./types.js').DatasetPlot | null>} */ (Promise.resolve(null)) };
  return {
    overview,
    window: (min, max) => {
      const time = overview.time;
      if (overview.group === 1 || (min <= time[0] && max >= time[time.length - 1])) return Promise.resolve(null);
      const key = `${min} ${max}`;
      if (last.key !== key) last = { key, reply: api(`${path}&from=${min}&to=${max}`) };
      return last.reply;
    },
  };
}
