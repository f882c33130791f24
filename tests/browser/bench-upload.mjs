// What an operator waits for with a real-sized record, timed in Debian's headless Chromium
// through the page alone: choose a CSV file, upload it, start the analysis against the preset
// in step 1 (the nominal Wood-Berry model) and stop when the verdict grid is drawn. Each run
// starts from a freshly loaded page, so that none draws over the plots of the one before.
//
// Prints one line per run, `bench-run {json}`: the whole time in milliseconds and the moments
// the page reached on the way, for benches/dashboard.rs to report. Asserts nothing about time.
//
// Usage: node bench-upload.mjs http://127.0.0.1:PORT FILE.csv [RUNS]
// Needs /usr/bin/chromium and `npm ci` here (scripts/install-browser-deps.sh).

import { existsSync, mkdtempSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { CHROMIUM, launch } from './chromium.mjs';

// A guard against a hung page, far above any time worth reporting.
const RUN_TIMEOUT_MS = 600_000;
const INSTALL = 'run `bash scripts/install-browser-deps.sh`';

const [baseArg, csv, runsArg] = process.argv.slice(2);
const base = (baseArg || '').replace(/\/$/, '');
const runs = Number(runsArg || 3);
if (!/^https?:\/\//.test(base) || !csv || !(runs >= 1)) {
  console.error('usage: node bench-upload.mjs <base-url of a running mpmscope service> <file.csv> [runs]');
  process.exit(2);
}
if (!existsSync(CHROMIUM)) {
  console.error(`no Chromium at ${CHROMIUM}: ${INSTALL}`);
  process.exit(1);
}
let chromium;
try {
  ({ chromium } = await import('playwright-core'));
} catch (e) {
  console.error(`playwright-core is not installed (${e.message}): ${INSTALL}`);
  process.exit(1);
}

const profile = mkdtempSync(join(tmpdir(), 'mpmscope-bench-chromium-'));
const context = await launch(chromium, profile);

/**
 * Installed in the page before the file is chosen: the moments the operator would see
 * (file chosen, stored, Analyse pressed, job finished, results drawn) on the page's clock,
 * and the main thread's long tasks, which say how much of a gap the page itself spent.
 */
function record() {
  const marks = {};
  const at = (name) => { if (!(name in marks)) marks[name] = performance.now(); };
  const longTasks = [];
  // Each poll of the job is a resource entry; the default buffer of 250 could drop the last.
  performance.setResourceTimingBufferSize(100_000);
  performance.clearResourceTimings();
  new PerformanceObserver((list) => {
    for (const entry of list.getEntries()) longTasks.push([entry.startTime, entry.duration]);
  }).observe({ type: 'longtask' });
  // Capture phase: the moment of the event itself, before the page's own listener runs.
  document.getElementById('csv-file').addEventListener('change', () => at('chosen'), { capture: true });
  document.getElementById('an-run').addEventListener('click', () => at('analyse_clicked'), { capture: true });
  const csvStatus = document.getElementById('csv-status');
  new MutationObserver(() => { if (/Stored as ds_/.test(csvStatus.textContent)) at('stored'); })
    .observe(csvStatus, { childList: true, characterData: true, subtree: true });
  const anStatus = document.getElementById('an-status');
  new MutationObserver(() => { if (/finished/.test(anStatus.textContent)) at('job_finished'); })
    .observe(anStatus, { childList: true, characterData: true, subtree: true });
  const results = document.getElementById('results');
  new MutationObserver(() => {
    if (results.dataset.state === 'loading') at('results_loading');
    if (results.dataset.state === 'ready') at('results_ready');
  }).observe(results, { attributes: true, attributeFilter: ['data-state'] });
  window.benchRecord = { marks, longTasks };
}

/** What the page recorded, relative to the moment the file was chosen. */
function collect() {
  const { marks, longTasks } = window.benchRecord;
  const zero = marks.chosen;
  const rel = (t) => Math.round(t - zero);
  const api = performance.getEntriesByType('resource')
    .filter((e) => e.name.includes('/api/v1/') && e.startTime >= zero)
    .map((e) => ({
      request: `${e.initiatorType === 'fetch' ? '' : `${e.initiatorType} `}${new URL(e.name).pathname}`,
      start: rel(e.startTime), end: rel(e.responseEnd), bytes: e.encodedBodySize,
    }));
  return {
    marks: Object.fromEntries(Object.entries(marks).map(([k, v]) => [k, rel(v)])),
    long_tasks: longTasks.filter(([start]) => start >= zero).map(([start, duration]) => [rel(start), Math.round(duration)]),
    api,
  };
}

let failed = false;
try {
  const page = context.pages()[0] ?? await context.newPage();
  page.setDefaultTimeout(RUN_TIMEOUT_MS);
  page.on('pageerror', (error) => console.error(`# page error: ${error.stack || error}`));
  for (let run = 1; run <= runs; run++) {
    await page.goto(`${base}/`);
    await page.waitForSelector('body[data-ready="true"]');
    const preset = await page.$eval('#preset-select', (s) => s.value);
    if (preset !== 'wood-berry') throw new Error(`step 1 holds ${preset}, not the nominal Wood-Berry model`);
    await page.click('#tab-upload');
    await page.evaluate(record);

    // The file is given by its path, as a file dialog would: Chromium reads it from disk
    // itself, where a buffer would be copied through the protocol first (and is capped at 50 MB).
    const started = performance.now();
    await page.setInputFiles('#csv-file', csv);
    await page.waitForSelector('#csv-upload:not([disabled])');
    await page.click('#csv-upload');
    await page.waitForSelector('#an-run:not([disabled])');
    await page.click('#an-run');
    await page.waitForFunction(() => {
      const section = document.getElementById('results');
      return section.dataset.state === 'ready' && section.dataset.analysisId &&
        document.querySelectorAll('#res-grid td[data-submodel]').length === 4;
    });
    // One frame more: the grid is in the DOM once the state is ready, on screen after a paint.
    await page.evaluate(() => new Promise((resolve) => requestAnimationFrame(() => setTimeout(() => {
      window.benchRecord.marks.painted = performance.now();
      resolve();
    }, 0))));
    const totalMs = performance.now() - started;

    const shown = await page.evaluate(() => ({
      flagged: Array.from(document.querySelectorAll('#res-grid td[data-submodel][data-flagged="true"]')).map((c) => c.dataset.submodel),
      app_error: document.getElementById('app-error').hidden ? '' : document.getElementById('app-error').textContent,
      render_errors: Array.from(document.querySelectorAll('.render-error')).map((n) => n.textContent),
    }));
    if (shown.app_error || shown.render_errors.length) {
      throw new Error(`the page failed to show the report: ${[shown.app_error, ...shown.render_errors].join(' | ')}`);
    }
    const timeline = await page.evaluate(collect);
    // The service's own account of the job, beside the page's: the difference is the time the
    // page took to notice it had finished.
    const id = await page.$eval('#results', (section) => section.dataset.analysisId);
    const job = await (await fetch(`${base}/api/v1/analyses/${encodeURIComponent(id)}`)).json();
    const serviceMs = (from, to) => (from && to ? Date.parse(to) - Date.parse(from) : null);
    const service = { queued_ms: serviceMs(job.created_at, job.started_at), job_ms: serviceMs(job.created_at, job.finished_at) };
    console.log(`bench-run ${JSON.stringify({ run, total_ms: Math.round(totalMs), flagged: shown.flagged, service, ...timeline })}`);
  }
} catch (error) {
  failed = true;
  console.error(`# the run did not finish: ${error.stack || error}`);
} finally {
  await context.close();
  rmSync(profile, { recursive: true, force: true });
}
process.exit(failed ? 1 : 0);
