// The views an MPC engineer expects, checked through the page by dashboard.test.mjs: the data
// preview after a simulation or an upload, and the history of runs (names, lineage, verdict
// grids, filter, links, delete).
//
// Each function takes the test's context: { page, check, apiJson, base, plotsDrawn, shots }.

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
