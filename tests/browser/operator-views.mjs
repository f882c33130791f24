// The views an MPC engineer expects, checked through the page by dashboard.test.mjs: the data
// preview after a simulation or an upload, the verdicts reconciled (which method rules, its
// disagreements marked), the history of runs (names, lineage, verdict grids, filter, links,
// delete), units on every channel's label, and the extended model as a file.
//
// Each function takes the test's context: { page, check, apiJson, base, plotsDrawn, shots }.

import { readFileSync } from 'node:fs';

/** The page's number text back as a number: a real minus sign, exponent form. */
const number = (text) => Number(text.replace(/−/g, '-'));
const close = (a, b) => Math.abs(a - b) <= 1e-3 * Math.max(Math.abs(a), Math.abs(b), 1e-9);

/**
 * The preview of `datasetId` is shown: the first rows and the summary as the API gives them,
 * headed with units, and its plots drawn.
 */
export async function checkPreview({ page, check, apiJson, plotsDrawn }, label, datasetId, units) {
  await page.waitForSelector(`#data-preview[data-dataset-id="${datasetId}"]:not([hidden])`, { timeout: 60_000 });
  const api = await apiJson(`/datasets/${datasetId}/preview?rows=8&points=600`);
  const shown = await page.evaluate(() => {
    const table = (name) => document.querySelector(`#data-preview table[data-table="${name}"]`);
    const cells = (tr) => Array.from(tr.cells).map((c) => c.textContent.trim());
    return {
      headers: Array.from(table('preview-rows').tHead.rows[0].cells).map((c) => ({ column: c.dataset.column, text: c.textContent })),
      rows: Array.from(table('preview-rows').tBodies[0].rows).map(cells),
      stats: Object.fromEntries(Array.from(table('preview-summary').tBodies[0].rows).map((tr) => [tr.dataset.stat, cells(tr).slice(1)])),
    };
  });
  check(`${label}: the preview's first rows are the data's first ${api.rows.length}`, shown.rows.length === api.rows.length &&
    shown.rows.every((row, k) => row.length === api.columns.length && row.every((text, c) => (api.rows[k][c] === null ? text === '' : close(number(text), api.rows[k][c])))),
    JSON.stringify(shown.rows.slice(0, 2)));
  check(`${label}: the preview sums up every column (count, min, max, mean) as the service computes them`,
    ['count', 'min', 'max', 'mean'].every((stat) => shown.stats[stat]?.length === api.columns.length &&
      shown.stats[stat].every((text, c) => (stat === 'count' ? Number(text) === api.summary[c].count : close(number(text), api.summary[c][stat])))) &&
      api.summary.every((s) => s.count === api.n_samples || s.column.startsWith('ym')),
    JSON.stringify(shown.stats));
  const headed = units.every(([column, text]) => shown.headers.some((h) => h.column === column && h.text.includes(text)));
  check(`${label}: the preview's columns are named with their channels and units`, headed, JSON.stringify(shown.headers.map((h) => h.text)));
  const plots = await plotsDrawn('#data-preview [data-plot="preview"]');
  check(`${label}: the preview plots the outputs and the inputs`, plots.length === 2 && plots.every((p) => p.ok), JSON.stringify(plots));
}

/**
 * The submodels where another method's verdict parts from the ruling one, from the report:
 * the structured tests (unless they rule) and each paper variant that ran, on what it computed.
 */
function expectedDisagreements(report) {
  const ruling = report.method?.name || 'structured';
  const flagged = new Set(report.flagged);
  const untested = new Set((report.tests || []).filter((t) => t.tested === false).map((t) => t.submodel));
  const others = [];
  if (ruling !== 'structured') others.push(['structured', (report.tests || []).filter((t) => t.tested !== false).map((t) => [t.submodel, t.flagged])]);
  for (const key of ['arx', 'fir']) {
    const result = report.paper?.[key]?.result;
    if (result && ruling !== `paper_${key}`) {
      others.push([`paper_${key}`, result.correlations.filter((c) => c.status === 'computed').map((c) => [c.submodel, c.flagged])]);
    }
  }
  const cells = new Map();
  for (const [method, verdicts] of others) {
    for (const [name, on] of verdicts) {
      if (untested.has(name) && !flagged.has(name)) continue;
      if (on !== flagged.has(name)) cells.set(name, [...(cells.get(name) || []), method]);
    }
  }
  return { ruling, cells };
}

/** The grid says which method rules and marks each disagreement with ≠, in words and a tooltip. */
export async function checkReconciled({ page, check }, label, report) {
  const { ruling, cells } = expectedDisagreements(report);
  const shown = await page.evaluate(() => ({
    ruling: document.getElementById('res-ruling').textContent,
    caption: document.querySelector('#res-grid caption').textContent,
    cells: Array.from(document.querySelectorAll('#res-grid td[data-submodel]')).map((td) => ({
      name: td.dataset.submodel, flagged: td.dataset.flagged === 'true', disagree: td.dataset.disagree || '', text: td.innerText,
      notes: Array.from(td.querySelectorAll('.disagree')).map((n) => ({ text: n.textContent, title: n.title, with: n.dataset.disagreeWith })),
    })),
  }));
  const rulingWords = { structured: 'structured re-identification (the default)', paper_arx: "the paper's partial correlation, ARX", paper_fir: "the paper's partial correlation, FIR" }[ruling];
  check(`${label}: the grid and its legend say which method's verdicts rule`,
    shown.ruling.includes(`ruling verdicts are those of ${rulingWords}`) && /which rules/.test(shown.caption), `${shown.ruling} | ${shown.caption}`);
  const marked = shown.cells.filter((c) => c.disagree).map((c) => `${c.name}:${c.disagree}`).sort();
  const expected = [...cells].map(([name, methods]) => `${name}:${methods.join(' ')}`).sort();
  console.log(`# ${label}: ruling ${ruling}; disagreements expected ${JSON.stringify(expected)}`);
  check(`${label}: exactly the cells where another method disagrees with the ruling verdict are marked ≠`,
    JSON.stringify(marked) === JSON.stringify(expected), `page ${JSON.stringify(marked)}, report ${JSON.stringify(expected)}`);
  const explained = shown.cells.filter((c) => c.disagree).every((c) => c.notes.length === c.disagree.split(' ').length &&
    c.notes.every((n) => n.text.startsWith('≠ ') && /flag/.test(n.text) && /verdict rules/.test(n.text) && n.title.length > 80));
  check(`${label}: every ≠ says in words which method disagrees and why the ruling one decides (tooltip)`, explained,
    JSON.stringify(shown.cells.filter((c) => c.disagree).map((c) => c.notes)));
  const quiet = shown.cells.filter((c) => !c.flagged).every((c) => !c.text.includes('⚠'));
  check(`${label}: a cell the ruling method does not flag carries no ⚠`, quiet,
    JSON.stringify(shown.cells.filter((c) => !c.flagged && c.text.includes('⚠')).map((c) => c.text)));
}

/** The extended model downloads as a file in the API's model form, and the API takes it as one. */
export async function checkExtendedDownload({ page, check, base }, report, folder) {
  const [download] = await Promise.all([page.waitForEvent('download'), page.click('#res-download-extended')]);
  const saved = `${folder}/extended-model.json`;
  await download.saveAs(saved);
  const model = JSON.parse(readFileSync(saved, 'utf8'));
  check('the extended model downloads as the report’s extended model', JSON.stringify(model) === JSON.stringify(report.extended_model),
    download.suggestedFilename());
  const response = await fetch(`${base}/api/v1/plants`, {
    method: 'POST', headers: { 'content-type': 'application/json' },
    body: JSON.stringify({ name: 'downloaded-extended-model', model }),
  });
  check('the downloaded extended model is accepted by the API as a model', response.status === 201, `${response.status} ${await response.text()}`);
}

/** Units on the 3×3 preset and on every channel's label of the Wood-Berry one. */
export async function checkUnits({ page, check }) {
  await page.selectOption('#preset-select', 'ogunnaike-ray');
  await page.waitForFunction(() => document.querySelectorAll('#mismatch-table td[data-submodel]').length === 9);
  const threeByThree = await page.evaluate(() => ({
    desc: document.getElementById('preset-desc').textContent,
    rows: Array.from(document.querySelectorAll('#mismatch-table tbody th')).map((th) => th.textContent),
  }));
  check('the 3×3 preset names every channel with its unit, or says that it has none',
    ['XD (mole fraction)', 'XS (mole fraction)', 'T19 (°C)', 'R (no unit given)', 'Ts = 1 min'].every((t) => threeByThree.desc.includes(t)) &&
      JSON.stringify(threeByThree.rows) === JSON.stringify(['XD (mole fraction)', 'XS (mole fraction)', 'T19 (°C)']),
    JSON.stringify(threeByThree));
  await page.selectOption('#preset-select', 'wood-berry');
  await page.waitForFunction(() => document.querySelectorAll('#mismatch-table td[data-submodel]').length === 4);
  const woodBerry = await page.evaluate(() => ({
    desc: document.getElementById('preset-desc').textContent,
    heads: Array.from(document.querySelectorAll('#mismatch-table th[scope]')).map((th) => th.textContent),
  }));
  check('Wood-Berry names every channel with its unit in step 1 and in the mismatch grid',
    ['XD (wt %)', 'XB (wt %)', 'R (lb/min)', 'S (lb/min)', 'Ts = 1 min'].every((t) => woodBerry.desc.includes(t)) &&
      JSON.stringify(woodBerry.heads) === JSON.stringify(['R (lb/min)', 'S (lb/min)', 'XD (wt %)', 'XB (wt %)']),
    JSON.stringify(woodBerry));
}

/** The result grid's channels carry their units. */
export async function checkGridUnits({ page, check }, label) {
  const heads = await page.$$eval('#res-grid th[scope]', (ths) => ths.map((th) => th.textContent));
  check(`${label}: the submodel matrix names its channels with their units`,
    JSON.stringify(heads) === JSON.stringify(['output ← input', 'R (lb/min)', 'S (lb/min)', 'XD (wt %)', 'XB (wt %)']), JSON.stringify(heads));
}

/** Whether the page shows the rows of the past runs' `list` that `ids` name, and only those. */
async function visibleRuns(page, list) {
  return page.$$eval(`${list} tr[data-id]`, (rows) => rows.filter((r) => !r.hidden).map((r) => r.dataset.id));
}

/**
 * The history: each run's name, model, injected mismatch and verdict grid; the re-run under
 * its parent; the filter; the `#analysis=` and `#simulation=` links, which restore steps 1
 * and 2 (the simulation's settings too: `gain` injected into `hidden`, `seed`); delete.
 */
export async function checkHistory({ page, check, apiJson, base, shots }, { analysisId, analysisName, rerunId, datasetId, hidden, gain, seed, report }) {
  const row = (id) => page.$eval(`#runs-analyses tr[data-id="${id}"]`, (tr) => ({
    text: tr.innerText, injected: tr.cells[2].innerText, depth: tr.dataset.depth, parent: tr.querySelector('[data-parent]')?.dataset.parent || '',
    children: tr.querySelector('[data-children]')?.dataset.children || '',
    grid: Array.from(tr.querySelectorAll('table.mini-grid td')).map((td) => ({ name: td.dataset.submodel, kind: td.className, mark: td.textContent })),
    gridLabel: tr.querySelector('table.mini-grid')?.getAttribute('aria-label') || '',
    links: Array.from(tr.querySelectorAll('a[href^="#analysis="]')).map((a) => a.getAttribute('href')),
  }));
  const first = await row(analysisId);
  check('a past analysis shows its name, its model and the mismatch injected into its data',
    first.text.includes(analysisName) && /wood-berry/.test(first.text) && first.injected.includes(hidden), first.text.replace(/\s+/g, ' '));
  const kinds = { mismatch: 'flagged', consistent: 'consistent', cannot_tell: 'undecided', no_path: 'untested' };
  const expectedGrid = report.tests.map((t) => ({ name: t.submodel, kind: report.flagged.includes(t.submodel) ? 'flagged' : kinds[t.verdict === 'mismatch' ? 'consistent' : t.verdict] }));
  check('a past analysis shows a small grid of its verdicts, in words for a screen reader too',
    first.grid.length === 4 && expectedGrid.every((e) => first.grid.some((g) => g.name === e.name && g.kind === e.kind)) &&
      report.flagged.every((name) => first.gridLabel.includes(`${name} mismatch`)),
    `${JSON.stringify(first.grid)} | ${first.gridLabel}`);
  const rerunView = await apiJson(`/analyses/${rerunId}`);
  const child = await row(rerunId);
  check('the re-run with the extended model is stored as the child of the first analysis', rerunView.request.parent_id === analysisId,
    JSON.stringify(rerunView.request.parent_id));
  check('the re-run names the mismatch its parent injected, still in the plant it simulates', child.injected.includes(hidden), child.injected);
  check('the history lists the re-run under its parent, each linking the other',
    child.depth === '1' && child.parent === analysisId && child.links.includes(`#analysis=${analysisId}`) &&
      first.depth === '0' && first.children.split(' ').includes(rerunId) && first.links.includes(`#analysis=${rerunId}`),
    JSON.stringify({ child: [child.depth, child.parent, child.links], parent: [first.depth, first.children] }));

  // The filter keeps the rows holding every word typed.
  await page.fill('#runs-filter', 're-run with its extended model');
  const filtered = await visibleRuns(page, '#runs-analyses');
  const total = await page.$$eval('#runs-analyses tr[data-id]', (rows) => rows.length);
  check('the filter box keeps only the runs that match', filtered.includes(rerunId) && !filtered.includes(analysisId) && filtered.length < total &&
    /of \d+ runs match/.test(await page.$eval('#runs-filter-status', (n) => n.textContent)), JSON.stringify(filtered));
  await page.fill('#runs-filter', '');
  check('an empty filter shows every run again', (await visibleRuns(page, '#runs-analyses')).length === total);
  await page.locator('#runs').screenshot({ path: `${shots}/7-history-1280.png` });

  // Links open the run they name: the re-run's analysis, then the first simulation.
  await page.click(`#runs-analyses tr[data-id="${analysisId}"] a[href="#analysis=${rerunId}"]`);
  await page.waitForFunction((id) => document.getElementById('results').dataset.analysisId === id &&
    document.getElementById('results').dataset.state === 'ready', rerunId, { timeout: 120_000 });
  check('an #analysis= link in the history opens that analysis', await page.evaluate(() => location.hash) === `#analysis=${rerunId}`);
  const simulationId = (await apiJson(`/datasets/${datasetId}`)).simulation_id;
  const [i, j] = [hidden[1], hidden[2]];
  const settings = () => page.evaluate((ids) => Object.fromEntries(ids.map((id) => [id, document.getElementById(id).value])), [`mm-${i}-${j}-gain`, 'sim-seed']);
  const rerunSettings = await settings();
  check('opening the re-run puts its simulation’s settings in step 2: the same seed, nothing injected',
    Number(rerunSettings[`mm-${i}-${j}-gain`]) === 1 && Number(rerunSettings['sim-seed']) === seed, JSON.stringify(rerunSettings));
  await page.click(`#runs-simulations tr[data-id="${simulationId}"] a[href="#simulation=${simulationId}"]`);
  await page.waitForSelector(`#data-current[data-dataset-id="${datasetId}"]`, { timeout: 120_000 });
  const firstSettings = await settings();
  check('a #simulation= link in the history takes that simulation’s model, settings and data into steps 1 and 2',
    await page.$eval('input[name="model-source"]:checked', (n) => n.value) === 'preset' &&
      await page.$eval('#preset-select', (n) => n.value) === 'wood-berry' &&
      Number(firstSettings[`mm-${i}-${j}-gain`]) === gain && Number(firstSettings['sim-seed']) === seed &&
      await page.$eval(`#mismatch-table td[data-submodel="${hidden}"]`, (td) => td.classList.contains('changed')),
    JSON.stringify(firstSettings));

  // Delete: the re-run's analysis, then its simulation; their data stay.
  const rerunSimulation = (await apiJson(`/datasets/${rerunView.dataset_id}`)).simulation_id;
  page.once('dialog', (dialog) => dialog.accept());
  await page.click(`#runs-analyses [data-delete="${rerunId}"]`);
  await page.waitForSelector(`#runs-analyses tr[data-id="${rerunId}"]`, { state: 'detached' });
  page.once('dialog', (dialog) => dialog.accept());
  await page.click(`#runs-simulations [data-delete="${rerunSimulation}"]`);
  await page.waitForSelector(`#runs-simulations tr[data-id="${rerunSimulation}"]`, { state: 'detached' });
  const gone = await Promise.all([`/analyses/${rerunId}`, `/simulations/${rerunSimulation}`, `/datasets/${rerunView.dataset_id}`]
    .map((path) => fetch(`${base}/api/v1${path}`).then((r) => r.status)));
  check('delete removes the analysis and the simulation from the server and the history; the data stay',
    JSON.stringify(gone) === JSON.stringify([404, 404, 200]) && (await row(analysisId)).children === '', JSON.stringify(gone));
}
