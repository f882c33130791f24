// The views an MPC engineer expects, checked through the page by dashboard.test.mjs: the data
// preview after a simulation or an upload.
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
