// The dashboard in Debian's headless Chromium, through the page alone: simulate Wood-Berry
// with one mismatch drawn at random (the seed is printed; MPMSCOPE_TEST_SEED repeats a run),
// analyse it, and check what the page shows against the API's own report (operator-views.mjs
// checks the data preview, the reconciled verdicts, units, the extended model's download and
// the history of runs); then upload a malformed CSV and check the error is shown. Screenshots
// go to ./screenshots/.
//
// Usage: node dashboard.test.mjs http://127.0.0.1:PORT
// Needs /usr/bin/chromium (apt-get install chromium) and `npm ci` here; never downloads a browser.

import { existsSync, mkdirSync, mkdtempSync, readFileSync, rmSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';
import { merged } from '../../static/js/thin.js';
import { checkExtendedDownload, checkGridUnits, checkHistory, checkPreview, checkReconciled, checkUnits } from './operator-views.mjs';
import { CHROMIUM, launch } from './chromium.mjs';

const HERE = dirname(fileURLToPath(import.meta.url));
const SHOTS = join(HERE, 'screenshots');
// Generous ceilings for a slow shared machine; nothing asserts how fast anything is.
const JOB_TIMEOUT_MS = 300_000;

const base = (process.argv[2] || '').replace(/\/$/, '');
if (!/^https?:\/\//.test(base)) {
  console.error('usage: node dashboard.test.mjs <base-url of a running mpmscope service>');
  process.exit(2);
}
if (!existsSync(CHROMIUM)) {
  console.error(`no Chromium at ${CHROMIUM}: run scripts/install-browser-deps.sh (apt-get install chromium)`);
  process.exit(1);
}
let chromium;
try {
  ({ chromium } = await import('playwright-core'));
} catch (e) {
  console.error(`playwright-core is not installed (${e.message}): run \`npm ci\` in tests/browser or scripts/install-browser-deps.sh`);
  process.exit(1);
}

// ------------------------------------------------------------------ checks and the random draw

const results = [];
function check(name, ok, detail = '') {
  results.push({ name, ok: Boolean(ok) });
  console.log(`${ok ? 'ok' : 'not ok'} - ${name}${detail ? ` (${detail})` : ''}`);
  return Boolean(ok);
}

/** mulberry32: a small seeded generator, so that a failing draw can be repeated. */
function rng(seed) {
  let a = seed >>> 0;
  return () => {
    a = (a + 0x6d2b79f5) >>> 0;
    let t = a;
    t = Math.imul(t ^ (t >>> 15), t | 1);
    t ^= t + Math.imul(t ^ (t >>> 7), t | 61);
    return ((t ^ (t >>> 14)) >>> 0) / 4294967296;
  };
}

const seed = process.env.MPMSCOPE_TEST_SEED ? Number(process.env.MPMSCOPE_TEST_SEED) : Date.now() % 2147483647;
console.log(`seed: ${seed} (set MPMSCOPE_TEST_SEED=${seed} to repeat this draw)`);
const random = rng(seed);

async function apiJson(path) {
  const response = await fetch(`${base}/api/v1${path}`);
  if (!response.ok) throw new Error(`GET ${path}: HTTP ${response.status} ${await response.text()}`);
  return response.json();
}

const sameSet = (a, b) => a.length === b.length && [...a].sort().every((x, i) => x === [...b].sort()[i]);

// ------------------------------------------------------------------ the browser

mkdirSync(SHOTS, { recursive: true });
const profile = mkdtempSync(join(tmpdir(), 'mpmscope-chromium-'));
const context = await launch(chromium, profile, { acceptDownloads: true });

// Every console error, page error, failed request and HTTP error is recorded with the phase it
// happened in; only the deliberate bad upload may produce errors, and only its own.
let phase = 'load';
const problems = [];
const page = context.pages()[0] ?? await context.newPage();
page.setDefaultTimeout(60_000);
page.on('console', (message) => {
  if (message.type() === 'error') problems.push({ phase, kind: 'console', text: message.text(), url: message.location()?.url || '' });
});
page.on('pageerror', (error) => problems.push({ phase, kind: 'pageerror', text: String(error.stack || error) }));
// Chromium ends a fetch answered 204 No Content (a DELETE) as ERR_ABORTED after its response
// has arrived (microsoft/playwright#32752): the page's fetch resolves, nothing failed.
const answeredNoContent = new WeakSet();
page.on('response', (response) => {
  if (response.status() === 204) answeredNoContent.add(response.request());
});
page.on('requestfailed', (request) => {
  // A download the page starts itself may be aborted by the browser once saved: not a failure.
  if (request.url().startsWith('blob:') || answeredNoContent.has(request)) return;
  problems.push({ phase, kind: 'requestfailed', text: `${request.method()} ${request.url()}: ${request.failure()?.errorText}` });
});
// Every API request the page makes, with its phase: some phases must make only a few.
const requests = [];
page.on('request', (request) => {
  if (request.url().includes('/api/v1/')) requests.push({ phase, method: request.method(), path: new URL(request.url()).pathname + new URL(request.url()).search });
});
page.on('response', (response) => {
  if (response.status() >= 400) {
    problems.push({ phase, kind: 'http', status: response.status(), method: response.request().method(), url: response.url(), text: `${response.request().method()} ${response.url()} → ${response.status()}` });
  }
});

/** Whether every plot in `selector` has drawn: a canvas with painted pixels or an SVG with shapes of some size. */
async function plotsDrawn(selector) {
  return page.$$eval(selector, (plots) => plots.map((plot) => {
    const canvas = plot.querySelector('canvas');
    if (canvas) {
      const { width, height } = canvas;
      if (!width || !height) return { ok: false, why: 'empty canvas' };
      const pixels = canvas.getContext('2d').getImageData(0, 0, width, height).data;
      let painted = 0;
      for (let k = 3; k < pixels.length; k += 4) if (pixels[k] > 0) painted++;
      return { ok: painted > 100, why: `${painted} painted pixels` };
    }
    const svg = plot.querySelector('svg');
    if (!svg) return { ok: false, why: 'neither canvas nor SVG' };
    const shapes = svg.querySelectorAll('line, rect, circle, path, polyline');
    const box = svg.getBBox();
    return { ok: shapes.length > 2 && box.width > 10 && box.height > 10, why: `${shapes.length} shapes, ${Math.round(box.width)}×${Math.round(box.height)}` };
  }));
}

/** What the checks of operator-views.mjs work with. */
const ctx = { page, check, apiJson, base, plotsDrawn, shots: SHOTS };

async function gridFlags(selector) {
  return page.$$eval(`${selector} td[data-submodel]`, (cells) => cells.map((c) => ({
    submodel: c.dataset.submodel, flagged: c.dataset.flagged === 'true', text: c.innerText,
  })));
}

/** The grid must show exactly the API report's flagged submodels, each with a symbol and a word. */
async function checkResults(label, analysisId, hidden) {
  const view = await apiJson(`/analyses/${analysisId}`);
  const report = view.report;
  check(`${label}: the API has a report for ${analysisId}`, view.status === 'succeeded' && report, view.status);
  const cells = await gridFlags('#res-grid');
  const shown = cells.filter((c) => c.flagged).map((c) => c.submodel);
  check(`${label}: the grid has one cell per submodel`, cells.length === 4, `${cells.length} cells`);
  check(`${label}: the grid marks exactly the submodels the API flags`, sameSet(shown, report.flagged),
    `grid ${JSON.stringify(shown)}, API ${JSON.stringify(report.flagged)}`);
  if (hidden) check(`${label}: the grid marks the hidden mismatch ${hidden}`, shown.includes(hidden), `grid ${JSON.stringify(shown)}`);
  const marked = cells.filter((c) => c.flagged).every((c) => c.text.includes('⚠') && /mismatch/i.test(c.text));
  check(`${label}: flagged cells carry a symbol and a word, not only a colour`, marked);
  for (const finding of report.findings || []) {
    const cell = cells.find((c) => c.submodel === finding.submodel);
    const causeWords = { gain: 'gain', time_constant: 'time constant', delay: 'dead time', dynamics: 'dynamics' };
    const written = (finding.causes || []).every((cause) => cell?.text.toLowerCase().includes(causeWords[cause] || cause));
    check(`${label}: the cell of ${finding.submodel} names its cause(s) ${JSON.stringify(finding.causes)}`, written, cell?.text.replace(/\s+/g, ' '));
  }

  const plots = await plotsDrawn('#results [data-plot]');
  const seriesPlots = await page.$$eval('#results [data-plot="series"]', (n) => n.length);
  check(`${label}: the time series are plotted (outputs, inputs, residuals)`, seriesPlots >= 4, `${seriesPlots} series plots`);
  check(`${label}: every plot has drawn (${plots.length} plots)`, plots.length >= 5 && plots.every((p) => p.ok),
    plots.filter((p) => !p.ok).map((p) => p.why).join('; ') || `${plots.length} drawn`);
  const stems = await page.$$eval('#results [data-plot="stem"]', (n) => n.length);
  if (report.paper) {
    check(`${label}: a cross-correlation stem plot per submodel of the paper's method`, stems >= 4, `${stems} stem plots`);
    const keyed = await page.$$eval('#results [data-plot="stem"]', (figures) => figures.map((f) => ({
      axis: f.querySelector('svg text[data-axis="y"]')?.textContent ?? '', legend: f.querySelector('[data-legend="stem"]')?.textContent ?? '',
    })));
    check(`${label}: every stem plot labels its y-axis and has a legend for its limit lines`,
      keyed.length === stems && keyed.every((k) => /corr/.test(k.axis) && /dashed red: limits −?-?0\.\d+ and 0\.\d+/.test(k.legend)),
      JSON.stringify(keyed.slice(0, 2)));
    const ppe = await page.$$eval('#res-paper table[data-table="ppe"]', (tables) => tables.map((t) => ({
      rows: t.tBodies[0]?.rows.length ?? 0, chosen: t.querySelectorAll('tbody tr.chosen').length,
    })));
    check(`${label}: the PPE tables are filled, each with its chosen order marked`, ppe.length > 0 && ppe.every((t) => t.rows > 0 && t.chosen === 1),
      JSON.stringify(ppe.slice(0, 6)));
    const params = await page.$$eval('#res-paper table[data-table="parameters"] tbody td', (tds) => tds.filter((td) => td.textContent.trim()).length);
    check(`${label}: the chosen models' parameters are tabulated`, params > 0, `${params} coefficients`);
    const compared = await page.$$eval('#res-paper table[data-table="methods"] tbody tr', (rows) => rows.length);
    check(`${label}: the methods are compared submodel by submodel`, compared === 4, `${compared} rows`);
  } else {
    console.log(`# ${label}: the report has no "paper" part (yet): no stem plots or PPE tables to check`);
  }

  const loop = report.improvement?.closed_loop;
  const tracking = await page.$$eval('#res-closed-loop table[data-table="tracking"] tbody tr',
    (rows) => rows.map((row) => Array.from(row.cells).map((cell) => cell.textContent.trim())));
  if (loop) {
    check(`${label}: the closed-loop ISE and IAE before and after are shown for each output`,
      tracking.length === loop.outputs.length && tracking.every((cells) => cells.length === 6 && cells.every((c) => c !== '' && c !== '—')),
      JSON.stringify(tracking));
    const shown = await page.evaluate(() => {
      const table = document.querySelector('#res-closed-loop table[data-table="tracking"]');
      return {
        plant: table?.dataset.plant,
        worse: Array.from(table?.tBodies[0].rows || []).filter((r) => r.dataset.worse === 'true').map((r) => Number(r.dataset.output)),
        stability: Array.from(document.querySelectorAll('#res-closed-loop table[data-table="stability"] tbody tr'))
          .map((r) => ({ loop: r.dataset.loop, stable: r.dataset.stable, radius: Number(r.cells[1].textContent.replace(/−/g, '-')) })),
      };
    });
    check(`${label}: the closed loop says which plant it ran on`, shown.plant === (loop.plant || 'simulated'), JSON.stringify(shown.plant));
    const worse = loop.outputs.filter((o) => o.worse).map((o) => o.output);
    check(`${label}: exactly the outputs tracked worse after are marked`, JSON.stringify(shown.worse) === JSON.stringify(worse), JSON.stringify(shown.worse));
    const radii = loop.stability ? [['before', loop.stability.spectral_radius_before, loop.stability.stable_before], ['after', loop.stability.spectral_radius_after, loop.stability.stable_after]] : [];
    check(`${label}: each loop's spectral radius and whether it is stable are shown`, shown.stability.length === radii.length &&
      radii.every(([key, radius, stable], k) => shown.stability[k].loop === key && shown.stability[k].stable === String(stable) &&
        Math.abs(shown.stability[k].radius - radius) <= 1e-3 * Math.max(1, Math.abs(radius))),
      JSON.stringify(shown.stability));
  } else {
    check(`${label}: no tracking table where the report has no closed-loop comparison`, tracking.length === 0, JSON.stringify(tracking));
  }

  // What the data hold besides model error: each output's noise model and the load steps.
  const disturbances = await page.evaluate(() => ({
    noise: document.querySelectorAll('#res-disturbances table[data-table="noise-models"] tbody tr').length,
    steps: Array.from(document.querySelectorAll('#res-disturbances table[data-table="load-steps"] tbody tr')).map((r) => Number(r.dataset.start)),
    none: Boolean(document.querySelector('#res-disturbances [data-load-steps="none"]')),
  }));
  check(`${label}: the noise model of every output is shown`, disturbances.noise === report.noise_models.length, JSON.stringify(disturbances));
  const loadSteps = (report.load_steps || []).map((s) => s.samples[0]);
  check(`${label}: the load steps found are listed, or their absence said`,
    JSON.stringify(disturbances.steps) === JSON.stringify(loadSteps) && disturbances.none === (loadSteps.length === 0), JSON.stringify(disturbances));

  // The measured outputs against both models' predictions: the page's fit is the report's,
  // and the estimation samples are shaded on the drawn canvas.
  const comparison = report.comparison;
  check(`${label}: the report compares the predictions with a fit per output`, comparison?.outputs?.length === 2 &&
    comparison.outputs.every((o) => Number.isFinite(o.fit_model_pct) && Number.isFinite(o.fit_extended_pct) && o.fit_model_pct <= 100),
    JSON.stringify(comparison?.outputs?.map((o) => [o.fit_model_pct, o.fit_extended_pct])));
  const fitRows = await page.$$eval('#res-comparison table[data-table="fit"] tbody tr', (rows) => rows.map((row) => Array.from(row.cells).map((c) => c.textContent.trim())));
  const pct = (x) => `${x.toFixed(2).replace('-', '−')} %`;
  check(`${label}: the fit table shows the report's fit % of both models for each output`, fitRows.length === 2 &&
    fitRows.every((cells, k) => cells[1] === pct(comparison.outputs[k].fit_model_pct) && cells[2] === pct(comparison.outputs[k].fit_extended_pct)),
    JSON.stringify(fitRows));
  const comparisonPlots = await page.$$eval('#res-comparison [data-plot="comparison"]', (boxes) => boxes.map((box) => {
    const canvas = box.querySelector('canvas');
    const legend = Array.from(box.querySelectorAll('.u-legend .u-label')).map((n) => n.textContent);
    // The shading is a translucent grey (85, 93, 102) on the transparent canvas, under the
    // lines: count its pixels along a few rows of the plotting area (a line held at one level
    // covers one row for long stretches) and keep the best.
    const ctx = canvas.getContext('2d');
    const { width, height } = canvas;
    const shadedIn = (y) => {
      const row = ctx.getImageData(0, Math.floor(height * y), width, 1).data;
      let shaded = 0;
      for (let k = 0; k < row.length; k += 4) if (row[k + 3] >= 20 && row[k + 3] <= 60 && Math.abs(row[k] - 85) < 20 && Math.abs(row[k + 2] - 102) < 20) shaded++;
      return shaded / width;
    };
    return { legend, shadedFraction: Math.max(...[0.1, 0.3, 0.5, 0.7].map(shadedIn)) };
  }));
  check(`${label}: one comparison plot per output with measured, given and extended lines`, comparisonPlots.length === 2 &&
    comparisonPlots.every((c) => ['given model', 'extended model'].every((l) => c.legend.includes(l)) && c.legend.some((l) => /^measured/.test(l))),
    JSON.stringify(comparisonPlots.map((c) => c.legend)));
  const heldShare = comparison.held_out[0] / report.n_samples;
  check(`${label}: the estimation samples are shaded on each comparison plot`, comparisonPlots.every((c) => c.shadedFraction > 0.5 * heldShare && c.shadedFraction < heldShare),
    `${comparisonPlots.map((c) => c.shadedFraction.toFixed(2)).join(', ')} of the width shaded, estimation ${heldShare.toFixed(2)} of the run`);

  // Step responses: one per submodel with a path, each reached from its grid cell.
  const steps = report.step_responses || [];
  const stepPlots = await page.$$eval('#res-steps [data-plot="step"]', (n) => n.map((x) => x.dataset.submodel));
  check(`${label}: a step-response plot for each submodel of the report`, steps.length === 4 && sameSet(stepPlots, steps.map((s) => s.submodel)),
    `${stepPlots.join(',')}`);
  // Each extended response settles at its submodel's gain in the report's extended model; a
  // finding of a wrong gain shows as two different final values.
  const gainOf = (sub) => (sub.den ? sub.num.at(-1) / sub.den.at(-1) : sub.gain ?? 0);
  const settled = steps.map((step) => {
    const [i, j] = [Number(step.submodel[1]) - 1, Number(step.submodel[2]) - 1];
    const gain = gainOf(report.extended_model.submodels[i][j]);
    return { name: step.submodel, gain, last: step.extended.at(-1), ok: Math.abs(step.extended.at(-1) - gain) <= 0.01 * Math.abs(gain) + 1e-9 };
  });
  check(`${label}: each extended step response settles at the gain of the report's extended model`, settled.length > 0 && settled.every((x) => x.ok),
    JSON.stringify(settled.filter((x) => !x.ok)));
  const gainFinding = (report.findings || []).find((f) => f.causes?.includes('gain'));
  const gainStep = gainFinding && steps.find((s) => s.submodel === gainFinding.submodel);
  if (gainStep) {
    const [lastModel, lastExtended] = [gainStep.model.at(-1), gainStep.extended.at(-1)];
    check(`${label}: the step response of ${gainStep.submodel}, found with a wrong gain, ends elsewhere under the extension`,
      Math.abs(lastModel - lastExtended) > 0.01 * Math.abs(lastModel), `final values ${lastModel} and ${lastExtended}`);
  }
  const target = gainStep?.submodel || steps.find((s) => report.flagged.includes(s.submodel))?.submodel || steps[0]?.submodel;
  if (target) {
    await page.click(`#res-grid td[data-submodel="${target}"] a[data-step-link]`);
    const reached = await page.evaluate((name) => ({
      focused: document.activeElement?.id, hash: location.hash,
      visible: (() => { const r = document.getElementById(`step-${name}`).getBoundingClientRect(); return r.top >= 0 && r.bottom <= window.innerHeight + 1; })(),
    }), target);
    check(`${label}: the grid cell of ${target} links to its step response and keeps the analysis address`,
      reached.focused === `step-${target}` && reached.visible && /analysis=/.test(reached.hash), JSON.stringify(reached));
  }

  const filled = await page.evaluate(() => {
    const rows = (sel) => Array.from(document.querySelectorAll(`${sel} tbody tr`));
    const full = (trs) => trs.length > 0 && trs.every((tr) => Array.from(tr.cells).every((c) => c.textContent.trim() !== ''));
    return {
      tests: rows('#res-tests').length, testsFull: full(rows('#res-tests')),
      findings: rows('#res-findings').length, findingsFull: full(rows('#res-findings')) || rows('#res-findings').length === 0,
      extended: document.querySelectorAll('#res-extended td[data-submodel]').length,
      renderErrors: Array.from(document.querySelectorAll('.render-error')).map((n) => n.textContent),
      appError: document.getElementById('app-error').hidden ? '' : document.getElementById('app-error').textContent,
    };
  });
  const nTests = (report.submodels || report.tests || []).length;
  check(`${label}: the submodel test table has a filled row per submodel`, filled.tests === nTests && nTests === 4 && filled.testsFull, `${filled.tests} rows`);
  check(`${label}: the findings table has a filled row per finding`, filled.findings === (report.findings || []).length && filled.findingsFull, `${filled.findings} rows`);
  check(`${label}: the extended model is tabulated`, filled.extended === 4, `${filled.extended} cells`);
  check(`${label}: nothing failed to render`, filled.renderErrors.length === 0 && !filled.appError, [...filled.renderErrors, filled.appError].join(' | '));
  await checkReconciled(ctx, label, report);
  await checkGridUnits(ctx, label);
  return report;
}

try {
  // ---------------------------------------------------------------- the vendored plotting library
  // static/vendor/uplot is a copy of the package the lockfile pins: the page must not drift from it.
  const vendored = join(HERE, '..', '..', 'static', 'vendor', 'uplot');
  const packaged = join(HERE, 'node_modules', 'uplot');
  for (const [file, from] of [['uPlot.iife.min.js', 'dist'], ['uPlot.min.css', 'dist'], ['LICENSE', '.']]) {
    const same = readFileSync(join(vendored, file)).equals(readFileSync(join(packaged, from, file)));
    check(`static/vendor/uplot/${file} is the locked package's`, same);
  }

  // ---------------------------------------------------------------- thinning long records
  // A zoomed window's points go in place of its part of the whole record's view: the chart
  // still spans the record, and the window is drawn from its own points alone.
  {
    const whole = [[0, 9, 10, 19, 20, 29], [1, 2, 3, 4, 5, 6]];
    const part = [[9, 10, 11, 12, 13], [7, 7, 7, 7, 7]];
    const [t, y] = merged(whole, part);
    check('a zoomed window replaces its span of the whole view and keeps the rest',
      t.join() === '0,9,10,11,12,13,19,20,29' && y.join() === '1,7,7,7,7,7,4,5,6', `${t.join()} / ${y.join()}`);
    check('an empty window leaves the whole view', merged(whole, [[], []]) === whole);
  }

  // ---------------------------------------------------------------- load
  await page.goto(`${base}/`);
  await page.waitForSelector('body[data-ready="true"]');
  check('the dashboard loads and lists the presets', await page.$eval('#preset-select', (s) => Array.from(s.options).some((o) => o.value === 'wood-berry')));

  // ---------------------------------------------------------------- entering a model
  await page.check('input[name="model-source"][value="custom"]');
  check('"Enter or paste" hides the preset picker and shows the model table',
    !(await page.isVisible('#preset-wrap')) && await page.isVisible('#model-table'));
  // A negative time constant is caught in its cell as it is typed, and nothing runs on it.
  const tau = '#model-table input[data-path="submodels[0][0].tau"]';
  await page.fill(tau, '-3');
  await page.press(tau, 'Tab');
  await page.waitForSelector('#model-error:not([hidden])');
  const tauError = await page.evaluate((selector) => ({
    text: document.getElementById('model-error').innerText,
    invalid: document.querySelector(selector).getAttribute('aria-invalid'),
  }), tau);
  check('a negative τ is refused in its cell, the cell named', /G11/.test(tauError.text) && /time constant/.test(tauError.text) && tauError.invalid === 'true',
    JSON.stringify(tauError));
  await page.click('#sim-run');
  await page.waitForSelector('#sim-error:not([hidden])');
  const simRefused = await page.$eval('#sim-error', (n) => n.innerText);
  check('Simulate refuses the model in step 1 and says why, not "plant"', /model in step 1/.test(simRefused) && /G11/.test(simRefused) && !/plant/i.test(simRefused),
    simRefused.replace(/\s+/g, ' '));
  await page.check('input[name="model-source"][value="preset"]');
  check('"Preset or stored plant" shows the picker again', await page.isVisible('#preset-wrap') && !(await page.isVisible('#custom-model')));
  await page.selectOption('#preset-select', 'wood-berry');
  await checkUnits(ctx);

  // ---------------------------------------------------------------- simulate a hidden mismatch
  phase = 'simulate';
  const submodels = await page.$$eval('#mismatch-table td[data-submodel]', (cells) => cells.map((c) => c.dataset.submodel));
  check('the mismatch grid has the 2×2 submodels of Wood-Berry', sameSet(submodels, ['G11', 'G12', 'G21', 'G22']), submodels.join(','));
  const hidden = submodels[Math.floor(random() * submodels.length)];
  const size = 0.3 + 0.3 * random();
  const gain = Number((1 + (random() < 0.5 ? -size : size)).toFixed(4));
  console.log(`# hidden mismatch: ${hidden} gain ×${gain}`);
  const [i, j] = [hidden[1], hidden[2]];
  await page.fill(`#mm-${i}-${j}-gain`, String(gain));
  await page.fill('#sim-seed', String(seed % 100000));
  await page.click('#sim-run');
  await page.waitForSelector('#data-current[data-dataset-id]', { timeout: JOB_TIMEOUT_MS });
  const datasetId = await page.$eval('#data-current', (n) => n.dataset.datasetId);
  check('the simulation produced a dataset', /^ds_/.test(datasetId), datasetId);
  await checkPreview(ctx, 'simulation', datasetId, [['y1', 'XD (wt %)'], ['u1', 'R (lb/min)'], ['r2', 'setpoint of XB (wt %)'], ['ym2', 'prediction of XB (wt %)']]);
  await page.screenshot({ path: join(SHOTS, '1-simulated-1280x800.png') });

  // ---------------------------------------------------------------- analyse
  phase = 'analyse';
  await page.evaluate(() => {
    const status = document.getElementById('an-status');
    window.analysisStatuses = [];
    new MutationObserver(() => window.analysisStatuses.push(status.textContent))
      .observe(status, { childList: true, characterData: true, subtree: true });
  });
  const analysisName = `hidden ${hidden} ×${gain}, draw ${seed}`;
  await page.fill('#an-name', analysisName);
  await page.click('#an-run');
  await page.waitForSelector('#results[data-state="ready"]', { timeout: JOB_TIMEOUT_MS });
  const progress = await page.evaluate(() => ({
    statuses: window.analysisStatuses, determinate: document.getElementById('an-progress').hasAttribute('value'),
  }));
  const running = progress.statuses.filter((text) => !/waiting for a worker|finished|succeeded/.test(text));
  const stages = /: (starting|preparing the data|testing every submodel( \(\d of 2 output rows done\))?|diagnosing the flagged submodels|re-running the closed loop|comparing the predictions)/;
  check('the analysis progress names its stages and claims no percentage', !progress.determinate && progress.statuses.length > 0 &&
    progress.statuses.every((text) => !/%/.test(text)) && running.every((text) => stages.test(text)),
    JSON.stringify(progress.statuses.slice(0, 8)));
  const analysisId = await page.$eval('#results', (n) => n.dataset.analysisId);
  const report = await checkResults('analysis', analysisId, hidden);
  await page.screenshot({ path: join(SHOTS, '2-results-1280x800.png') });
  await page.screenshot({ path: join(SHOTS, '3-results-full-page-1280.png'), fullPage: true });
  await page.locator('#res-comparison').screenshot({ path: join(SHOTS, '3b-comparison-1280.png') });
  await page.locator('#res-steps').screenshot({ path: join(SHOTS, '3c-step-responses-1280.png') });

  // Zoom from the keyboard: the time axis narrows.
  const window = () => page.$eval('#res-series', (n) => `${n.dataset.xMin}…${n.dataset.xMax}`);
  const before = await window();
  await page.focus('[data-zoom="in"]');
  await page.keyboard.press('Enter');
  const after = await window();
  check('the time series zoom from the keyboard', before !== after && !after.includes('undefined'), `${before} → ${after}`);
  await page.click('[data-zoom="reset"]');

  // The report download is the API's report.
  const [download] = await Promise.all([page.waitForEvent('download'), page.click('#res-download-report')]);
  const saved = join(profile, 'report.json');
  await download.saveAs(saved);
  const downloaded = JSON.parse(readFileSync(saved, 'utf8'));
  check('the downloaded report is the API\'s report', JSON.stringify(downloaded.report?.flagged) === JSON.stringify(report.flagged));
  await checkExtendedDownload(ctx, report, profile);
  const csvHref = await page.$eval('#res-download-csv', (a) => a.getAttribute('href'));
  const csv = await fetch(new URL(csvHref, base));
  check('the data download link serves the CSV', csv.ok && (await csv.text()).startsWith('k,'), csvHref);

  // ---------------------------------------------------------------- narrow window
  await page.setViewportSize({ width: 400, height: 860 });
  await page.waitForTimeout(300); // let the resize observer settle the plots before measuring
  const overflow = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
  check('a narrow window (400 px) does not scroll sideways', overflow <= 1, `${overflow} px too wide`);
  await page.screenshot({ path: join(SHOTS, '4-results-narrow-400.png'), fullPage: true });
  await page.setViewportSize({ width: 1280, height: 800 });

  // ---------------------------------------------------------------- re-run with the extended model
  phase = 'rerun';
  await page.click('#res-rerun');
  await page.waitForFunction((previous) => {
    const section = document.getElementById('results');
    return section.dataset.analysisId !== previous && section.dataset.state === 'ready';
  }, analysisId, { timeout: JOB_TIMEOUT_MS });
  const rerunId = await page.$eval('#results', (n) => n.dataset.analysisId);
  const rerun = await apiJson(`/analyses/${rerunId}`);
  check('the re-run analysed new data against the extended model', typeof rerun.request.model === 'object' && rerun.dataset_id !== datasetId,
    `model ${JSON.stringify(rerun.request.model).slice(0, 60)}…`);
  await checkResults('re-run', rerunId, null);
  await page.screenshot({ path: join(SHOTS, '5-rerun-1280x800.png') });

  // ---------------------------------------------------------------- the paper's method as the verdict
  // The same data analysed with the paper's ARX variant chosen in the options (offered when the
  // service's schema has a method choice): the grid must follow that method's verdict.
  const methods = await page.$$eval('#analysis-options select[data-option="method"] option', (o) => o.map((x) => x.value));
  if (methods.includes('paper_arx')) {
    phase = 'paper-arx';
    await page.click('#tab-existing');
    await page.waitForSelector(`#dataset-select option[value="${datasetId}"]`, { state: 'attached' });
    await page.selectOption('#dataset-select', datasetId);
    await page.click('#dataset-use');
    await page.waitForSelector(`#data-current[data-dataset-id="${datasetId}"]`);
    await page.click('#tab-sim');
    await page.selectOption('#analysis-options select[data-option="method"]', 'paper_arx');
    // The paper's settings are options of their own: a range that runs backwards is refused
    // with the field named, then ARX orders 2 to 3, where every choice is at an end.
    const arxOrders = '#analysis-options [data-option="paper.arx_orders"] input';
    check('the analysis options offer the paper\'s order ranges, largest lag and limit',
      await page.$$eval('#analysis-options [data-option^="paper."]', (n) => n.map((x) => x.dataset.option).sort().join(',')) ===
        'paper.arx_orders,paper.fir_orders,paper.limit_sigmas,paper.max_lag');
    phase = 'paper-options-refused';
    await page.fill(`${arxOrders} >> nth=0`, '5');
    await page.fill(`${arxOrders} >> nth=1`, '2');
    await page.click('#an-run');
    await page.waitForSelector('#an-error:not([hidden])');
    const refusedOrders = await page.evaluate(() => ({
      text: document.getElementById('an-error').innerText, title: document.getElementById('an-error').title,
      marked: document.querySelector('#analysis-options [data-option="paper.arx_orders"]').classList.contains('invalid'),
    }));
    check('ARX orders 5 to 2 are refused by the service, the field named and marked', /arx_orders|ARX orders/.test(refusedOrders.text + refusedOrders.title) &&
      /422/.test(refusedOrders.title) && refusedOrders.marked, JSON.stringify(refusedOrders));
    phase = 'paper-arx';
    await page.fill(`${arxOrders} >> nth=0`, '2');
    await page.fill(`${arxOrders} >> nth=1`, '3');
    // A limit of 2.5σ in place of the paper's 3σ: the method's description must say so.
    const limitSigmas = '#analysis-options input[data-option="paper.limit_sigmas"]';
    await page.fill(limitSigmas, '2.5');
    const previous = await page.$eval('#results', (n) => n.dataset.analysisId);
    await page.click('#an-run');
    await page.waitForFunction((prev) => {
      const section = document.getElementById('results');
      return section.dataset.analysisId !== prev && section.dataset.state === 'ready';
    }, previous, { timeout: JOB_TIMEOUT_MS });
    const paperId = await page.$eval('#results', (n) => n.dataset.analysisId);
    // Only the grid's agreement with the API is asserted: the paper's method itself may miss the
    // hidden mismatch or blame another submodel of its row (docs/paper-reproduction.md).
    const paperReport = await checkResults('paper ARX', paperId, null);
    console.log(`# paper ARX flags ${JSON.stringify(paperReport.flagged)}; the hidden mismatch is ${hidden}`);
    check("paper ARX: the report's method is the one chosen on the page", paperReport.method?.name === 'paper_arx', paperReport.method?.name);
    const paperView = await apiJson(`/analyses/${paperId}`);
    const arxModels = paperReport.paper.arx.result?.models || [];
    check('paper ARX: the request carries the orders set on the page and every sweep tried orders 2 and 3',
      JSON.stringify(paperView.request.paper?.arx_orders) === '[2,3]' && arxModels.length > 0 && arxModels.every((mdl) => mdl.table.map((r) => r.na).join() === '2,3'),
      JSON.stringify(paperView.request.paper));
    const methodText = await page.$eval('#res-verdict .method-desc', (n) => n.innerText).catch(() => '');
    const arxLimit = paperReport.paper.arx.result?.correlations?.find((c) => c.status === 'computed')?.limit;
    check('paper ARX: the method\'s description states the 2.5σ limit set on the page, not the paper\'s 3σ',
      paperView.request.paper?.limit_sigmas === 2.5 && /±2\.5\/√N = ±/.test(methodText) && !/3\/√N/.test(methodText) &&
        methodText.includes(`±${arxLimit?.toPrecision(4)}`),
      `${methodText} (limit ${arxLimit})`);
    const edgeNote = await page.$eval('#res-paper [data-paper="ARX"] [data-edge-orders]', (n) => ({ names: n.dataset.edgeOrders.split(' ').sort(), text: n.innerText })).catch(() => null);
    check('paper ARX: a warning names every decorrelation model whose chosen order is at an end of the range',
      edgeNote !== null && JSON.stringify(edgeNote.names) === JSON.stringify(arxModels.map((mdl) => mdl.name).sort()) && /widen/.test(edgeNote.text),
      JSON.stringify(edgeNote));
    await page.fill(`${arxOrders} >> nth=0`, '');
    await page.fill(`${arxOrders} >> nth=1`, '');
    await page.fill(limitSigmas, '');
    await page.screenshot({ path: join(SHOTS, '5b-paper-arx-1280x800.png') });
    await page.selectOption('#analysis-options select[data-option="method"]', '');
  } else {
    console.log(`# the service offers no method choice (${JSON.stringify(methods)}): the paper's method as the verdict is not exercised`);
  }

  // ---------------------------------------------------------------- past runs
  phase = 'runs-list';
  // The status is written once the lists are drawn: cleared first, it marks this refresh's end.
  await page.$eval('#runs-status', (n) => { n.textContent = ''; });
  await page.click('#runs-refresh');
  await page.waitForFunction(() => /stored/.test(document.getElementById('runs-status').textContent));
  await page.waitForSelector(`#runs-analyses tr[data-id="${rerunId}"]`);
  const listed = requests.filter((r) => r.phase === 'runs-list').map((r) => `${r.method} ${r.path}`);
  check('the past runs are listed with one request per kind, none per job',
    listed.filter((r) => /^GET \/api\/v1\/(analyses|simulations)\?/.test(r)).length >= 2 && !listed.some((r) => /\/(analyses|simulations)\/[a-z]+_/.test(r)),
    JSON.stringify(listed));
  phase = 'runs';
  check('the past runs list both analyses', await page.$$eval('#runs-analyses tr[data-id]', (rows, ids) => ids.every((id) => rows.some((r) => r.dataset.id === id)), [analysisId, rerunId]));
  const runRow = (list, id) => page.$eval(`${list} tr[data-id="${id}"]`, (row) => row.innerText);
  const firstRow = await runRow('#runs-analyses', analysisId);
  const flaggedWords = report.flagged.length ? report.flagged : ['none flagged'];
  check('a past analysis shows its data, model and what it flagged', /wood-berry/.test(firstRow) && flaggedWords.every((name) => firstRow.includes(name)),
    firstRow.replace(/\s+/g, ' '));
  const simulationRow = await runRow('#runs-simulations', (await apiJson(`/datasets/${datasetId}`)).simulation_id);
  check('a past simulation shows its plant and the mismatch injected', /wood-berry/.test(simulationRow) && simulationRow.includes(hidden),
    simulationRow.replace(/\s+/g, ' '));

  // Opening a stored analysis brings its model and data back into steps 1 and 2.
  const openStored = async (id) => {
    await page.click(`#runs-analyses tr[data-id="${id}"] button`);
    await page.waitForFunction((wanted) => {
      const section = document.getElementById('results');
      return section.dataset.analysisId === wanted && section.dataset.state === 'ready';
    }, id, { timeout: JOB_TIMEOUT_MS });
    return page.evaluate(() => ({
      dataset: document.getElementById('data-current').dataset.datasetId,
      source: document.querySelector('input[name="model-source"]:checked').value,
      preset: document.getElementById('preset-select').value,
    }));
  };
  const openedRerun = await openStored(rerunId);
  check('opening the re-run puts its extended model in step 1 and its data in step 2',
    openedRerun.source === 'custom' && openedRerun.dataset === rerun.dataset_id, JSON.stringify(openedRerun));
  const openedFirst = await openStored(analysisId);
  check('opening the first analysis puts Wood-Berry back in step 1 and its data in step 2',
    openedFirst.source === 'preset' && openedFirst.preset === 'wood-berry' && openedFirst.dataset === datasetId, JSON.stringify(openedFirst));
  await checkHistory(ctx, { analysisId, analysisName, rerunId, datasetId, hidden, gain, seed: seed % 100000, report });

  // ---------------------------------------------------------------- an upload is previewed too
  phase = 'upload-preview';
  const recorded = await (await fetch(new URL(csvHref, base))).text();
  await page.click('#tab-upload');
  await page.setInputFiles('#csv-file', { name: 'recorded.csv', mimeType: 'text/csv', buffer: Buffer.from(recorded) });
  await page.waitForSelector('#csv-upload:not([disabled])');
  await page.click('#csv-upload');
  await page.waitForFunction(() => /Stored as ds_/.test(document.getElementById('csv-status').textContent), null, { timeout: JOB_TIMEOUT_MS });
  const uploadedId = await page.$eval('#data-current', (n) => n.dataset.datasetId);
  await checkPreview(ctx, 'upload', uploadedId, [['y2', 'XB (wt %)'], ['u2', 'S (lb/min)']]);
  await page.locator('#data-preview').screenshot({ path: join(SHOTS, '5c-upload-preview-1280.png') });

  // The uploaded record analysed: no simulation says what the plant is, so the closed loop
  // runs on the extended model as the plant's estimate.
  phase = 'upload-analyse';
  const shownBefore = await page.$eval('#results', (section) => section.dataset.analysisId);
  await page.waitForSelector('#an-run:not([disabled])');
  await page.click('#an-run');
  await page.waitForFunction((old) => {
    const section = document.getElementById('results');
    return section.dataset.state === 'ready' && section.dataset.analysisId && section.dataset.analysisId !== old;
  }, shownBefore, { timeout: JOB_TIMEOUT_MS });
  const uploadAnalysisId = await page.$eval('#results', (section) => section.dataset.analysisId);
  const uploadReport = await checkResults('upload analysis', uploadAnalysisId, hidden);
  check("the uploaded record's closed loop runs on the extended model as the plant's estimate",
    uploadReport.improvement?.closed_loop?.plant === 'estimate', JSON.stringify(uploadReport.improvement?.closed_loop?.plant));

  // ---------------------------------------------------------------- a malformed CSV
  phase = 'bad-upload';
  await page.focus('#tab-sim');
  await page.keyboard.press('ArrowRight');
  check('the data tabs answer the arrow keys', await page.$eval('#tab-upload', (t) => t.getAttribute('aria-selected') === 'true'));
  // A text file is refused before any column is offered for mapping.
  const note = 'Dear team, the column is back on line, all good\nThanks, Bob\n';
  await page.setInputFiles('#csv-file', { name: 'shift-notes.txt', mimeType: 'text/plain', buffer: Buffer.from(note) });
  await page.waitForSelector('#csv-error:not([hidden])');
  const refused = await page.evaluate(() => ({
    text: document.getElementById('csv-error').innerText,
    mapping: !document.getElementById('csv-mapping').hidden,
    upload: !document.getElementById('csv-upload').disabled,
  }));
  check('a text file is refused as not a dataset CSV, and no mapping is offered',
    /shift-notes\.txt is not a dataset CSV/.test(refused.text) && !refused.mapping && !refused.upload, JSON.stringify(refused));

  // A file whose columns need a mapping, uploaded before the mapping is complete: the page
  // names the field in words and keeps its code for the tooltip.
  await page.setInputFiles('#csv-file', { name: 'other-names.csv', mimeType: 'text/csv', buffer: Buffer.from('a,b,c,d,e,f\n1,2,3,4,5,6\n2,3,4,5,6,7\n') });
  await page.waitForSelector('#csv-mapping:not([hidden])');
  await page.click('#csv-upload');
  await page.waitForSelector('#csv-error:not([hidden])');
  const mappingError = await page.$eval('#csv-error', (n) => ({ text: n.innerText, title: n.title }));
  check('an incomplete mapping names the field in words, its code only in the tooltip',
    /setpoint of XD/.test(mappingError.text) && !/missing_column|map-r-1/.test(mappingError.text) && /missing_column/.test(mappingError.title),
    JSON.stringify(mappingError));

  const broken = 'k,r1,r2,u1,u2,y1,y2\n0,3,-0.3,3.9,0.22,0,0\n1,3,-0.3,not-a-number,0.2,0.1,0\n2,3,-0.3\n';
  await page.setInputFiles('#csv-file', { name: 'broken.csv', mimeType: 'text/csv', buffer: Buffer.from(broken) });
  await page.waitForSelector('#csv-upload:not([disabled])');
  await page.click('#csv-upload');
  await page.waitForSelector('#csv-error:not([hidden])');
  const errorText = await page.$eval('#csv-error', (n) => n.innerText);
  check('a malformed CSV shows the service\'s error', /broken\.csv/.test(errorText) && errorText.length > 30, errorText.replace(/\s+/g, ' '));
  check('the error names where the file is wrong', /row|line|column|u1|field/i.test(errorText), errorText.replace(/\s+/g, ' '));
  await page.screenshot({ path: join(SHOTS, '6-bad-csv-1280x800.png') });
  // A file without y2: the message names the missing column, not a count of setpoints.
  const noY2 = 'k,r1,r2,u1,u2,y1\n0,3,-0.3,3.9,0.22,0\n1,3,-0.3,3.8,0.2,0.1\n2,3,-0.3,3.8,0.2,0.1\n';
  await page.setInputFiles('#csv-file', { name: 'no-y2.csv', mimeType: 'text/csv', buffer: Buffer.from(noY2) });
  await page.waitForSelector('#csv-upload:not([disabled])');
  await page.click('#csv-upload');
  await page.waitForFunction(() => /no-y2\.csv/.test(document.getElementById('csv-error').innerText));
  const noY2Error = await page.$eval('#csv-error', (n) => n.innerText);
  check('a CSV without y2 is told that column y2 is missing', /column y2 is missing/.test(noY2Error), noY2Error.replace(/\s+/g, ' '));

  // ---------------------------------------------------------------- a reload during a simulation
  // A long run, so that it is still going when the page reloads: its progress counts samples,
  // and the reloaded page takes the job up again from its address.
  phase = 'reload-simulation';
  // Long enough to be running when the page first reads it, however fast the loop gets.
  const longRun = 200_000;
  await page.click('#tab-sim');
  await page.fill('#sim-n', String(longRun));
  await page.click('#sim-run');
  await page.waitForFunction((n) => new RegExp(`sample \\d+ of ${n}`).test(document.getElementById('sim-status').textContent), longRun, { timeout: JOB_TIMEOUT_MS });
  const during = await page.evaluate(() => {
    const bar = document.getElementById('sim-progress');
    return { status: document.getElementById('sim-status').textContent, hash: location.hash, determinate: bar.hasAttribute('value'), value: bar.value, max: bar.max, shown: !bar.hidden };
  });
  const runningId = /simulation=([\w-]+)/.exec(during.hash)?.[1];
  check('a running simulation counts its samples on a determinate bar and puts its job in the address',
    Boolean(runningId) && during.determinate && during.shown && during.max === 1 && during.value >= 0 && during.value <= 1, JSON.stringify(during));
  await page.reload();
  await page.waitForSelector('body[data-ready="true"]');
  const afterReload = await page.evaluate(() => ({ status: document.getElementById('sim-status').textContent, disabled: document.getElementById('sim-run').disabled }));
  await page.waitForSelector('#data-current[data-dataset-id]', { timeout: JOB_TIMEOUT_MS });
  const longView = await apiJson(`/simulations/${runningId}`);
  const resumedData = await page.$eval('#data-current', (n) => n.dataset.datasetId);
  check('after a reload the page follows the same simulation and takes its data', longView.status === 'succeeded' && resumedData === longView.dataset_id &&
    (afterReload.disabled || /finished/.test(afterReload.status) || afterReload.status.includes(runningId)),
    `${JSON.stringify(afterReload)}; data ${resumedData}, simulation ${longView.status} → ${longView.dataset_id}`);
  const resumedMeta = await apiJson(`/datasets/${resumedData}`);
  check('the resumed simulation\'s data have all its samples', resumedMeta.n_samples === longRun, `${resumedMeta.n_samples} samples`);

  // ---------------------------------------------------------------- a long record's charts
  // 200 000 samples are more than a chart is sent: the page draws the record thinned by the
  // service and asks again for each window it is zoomed to, once for all its charts.
  phase = 'long-record-zoom';
  const accepted = await (await fetch(`${base}/api/v1/analyses`, {
    method: 'POST', headers: { 'content-type': 'application/json' }, body: JSON.stringify({ dataset_id: resumedData, model: 'wood-berry' }),
  })).json();
  let longJob = { status: 'queued' };
  for (const started = Date.now(); !['succeeded', 'failed'].includes(longJob.status) && Date.now() - started < JOB_TIMEOUT_MS;) {
    await new Promise((resolve) => setTimeout(resolve, 200));
    longJob = await apiJson(`/analyses/${accepted.id}`);
  }
  await page.goto('about:blank');
  await page.goto(`${base}/#analysis=${accepted.id}`);
  await page.waitForFunction((id) => {
    const section = document.getElementById('results');
    return section.dataset.state === 'ready' && section.dataset.analysisId === id;
  }, accepted.id, { timeout: JOB_TIMEOUT_MS });
  const windowsAsked = () => page.evaluate(() => performance.getEntriesByType('resource')
    .filter((e) => /\/plot\?/.test(e.name) && /[?&]from=/.test(e.name)).length);
  const overviewAsked = await page.evaluate(() => performance.getEntriesByType('resource')
    .filter((e) => /\/plot\?points=\d+$/.test(e.name)).length);
  const zoomSteps = 3;
  for (let step = 1; step <= zoomSteps; step++) {
    await page.click('[data-zoom="in"]');
    await page.waitForFunction((n) => performance.getEntriesByType('resource')
      .filter((e) => /\/plot\?/.test(e.name) && /[?&]from=/.test(e.name)).length >= n, step, { timeout: 10_000 });
  }
  await page.waitForTimeout(300);
  const longPlots = await plotsDrawn('#res-series [data-plot]');
  check('a long record is sent to its charts thinned, once, and each zoom asks for its window once for all charts',
    longJob.status === 'succeeded' && overviewAsked === 1 && (await windowsAsked()) === zoomSteps && longPlots.length >= 4 && longPlots.every((p) => p.ok),
    `analysis ${longJob.status}; ${overviewAsked} overview, ${await windowsAsked()} windows for ${zoomSteps} zoom steps; ${longPlots.filter((p) => p.ok).length}/${longPlots.length} charts drawn`);

  // ---------------------------------------------------------------- nothing else went wrong
  // The reload cancels the requests the page had in flight.
  const cancelledByReload = (p) => p.phase === 'reload-simulation' && p.kind === 'requestfailed' && /ERR_ABORTED/.test(p.text);
  const refusedOptions = (p) => p.phase === 'paper-options-refused' && /\/api\/v1\/analyses$/.test(p.url) &&
    ((p.kind === 'http' && p.status === 422) || (p.kind === 'console' && /status of 422/.test(p.text)));
  const expected = (p) => cancelledByReload(p) || refusedOptions(p) || (p.phase === 'bad-upload' && (
    (p.kind === 'http' && p.method === 'POST' && /\/api\/v1\/datasets$/.test(p.url) && p.status >= 400 && p.status < 500) ||
    (p.kind === 'console' && /status of 4\d\d/.test(p.text) && /\/api\/v1\/datasets$/.test(p.url))));
  const badUploadAnswered = problems.some((p) => p.kind === 'http' && expected(p));
  check('the bad upload was refused by the service with a 4xx', badUploadAnswered);
  const unexpected = problems.filter((p) => !expected(p));
  check('no console error, page error or failed request', unexpected.length === 0, unexpected.map((p) => `[${p.phase}] ${p.kind}: ${p.text}`).join('\n  '));
} catch (error) {
  check(`the run went through (stopped in phase "${phase}")`, false, error.stack || String(error));
  await page.screenshot({ path: join(SHOTS, `failure-${phase}.png`), fullPage: true }).catch(() => {});
  for (const p of problems) console.log(`# [${p.phase}] ${p.kind}: ${p.text}`);
} finally {
  await context.close();
  rmSync(profile, { recursive: true, force: true });
}

const failed = results.filter((r) => !r.ok).length;
console.log(`screenshots: ${SHOTS}`);
console.log(`${results.length - failed} passed, ${failed} failed`);
process.exit(failed ? 1 : 0);
