// @ts-check
// Step 4, the results of one analysis: the verdict, the submodel matrix, the improvement on
// held-out data, the findings and every test, the extended model, the time series and the
// paper's method; and the report's download.

import { API, ApiError, api, plotSource } from './api.js';
import { $, $$, el, setStatus } from './dom.js';
import { clearError } from './feedback.js';
import { renderClosedLoop, renderDisturbances } from './closed-loop.js';
import { renderComparison, renderStepResponses, resizeComparison, stepLink } from './compare.js';
import { fmt, fmtP, fmtTime, isNum, signedPct } from './format.js';
import { adoptModel, renderModelView } from './model-editor.js';
import { METHOD_LABELS, describeMismatches, dims, inputName, isZeroPath, outputName, parseSubName, resolveModel, subName, unitsFor, withUnit } from './models.js';
import { renderPaper } from './paper.js';
import { CHART_POINTS, drawSeries, improvementChart, resizePreview, resizeSeries, zoomSeries } from './plots.js';
import { addedDelay, factor, injectedFor, paperBlocks, submodelTests } from './report.js';
import { setResult, state } from './state.js';

/**
 * Shows the finished analysis `job` with its data, model and (when simulated) simulation.
 * @param {import('./types.js').Job} job
 */
export async function showAnalysis(job) {
  const section = $('#results');
  section.dataset.state = 'loading';
  const report = job.report;
  if (!report) throw new ApiError(0, 'no_report', `analysis ${job.id} has no report`, null);
  const datasetId = job.dataset_id || job.request?.dataset_id;
  const [meta, plot, model] = await Promise.all([
    api(`/datasets/${encodeURIComponent(datasetId)}`),
    plotSource(datasetId, CHART_POINTS),
    resolveModel(job.request?.model ?? state.modelRef),
  ]);
  const sim = meta.simulation_id ? await api(`/simulations/${encodeURIComponent(meta.simulation_id)}`).catch((e) => {
    if (e.status === 404) return null; // the simulation was deleted; its dataset stays
    throw e;
  }) : null;
  setResult({ job, report, meta, plot, model, sim });
  history.replaceState(null, '', `#analysis=${job.id}`);
  section.hidden = false;
  section.dataset.analysisId = job.id;
  renderResults();
  section.dataset.state = 'ready';
  section.scrollIntoView({ block: 'start' });
}

/**
 * Runs `render` into `container`; a failure is shown there and marked for everyone to see.
 * @param {HTMLElement} container @param {string} what @param {() => void} render
 */
function guarded(container, what, render) {
  try {
    render();
  } catch (e) {
    container.replaceChildren(el('div', { class: 'error render-error', role: 'alert' },
      el('strong', { text: `Could not show ${what}: ${e.message}` }),
      el('span', { text: ' (the report may have a shape this page does not know; download the JSON to see it)' })));
  }
}

function renderResults() {
  const { job, report, meta, model, sim } = state.result;
  const u = unitsFor(model);
  const method = report.method || {};
  const modelLabel = typeof job.request?.model === 'string' ? job.request.model : 'an inline model';
  const nId = report.data?.n_identification ?? report.n_identification;
  const nAll = report.data?.n_samples ?? report.n_samples ?? meta.n_samples;
  $('#res-meta').textContent = [
    `Analysis ${job.id} of ${meta.id} (${nAll} samples${isNum(nId) ? `; samples 0–${nId - 1} estimate, ${nId}–${nAll - 1} judge` : ''})`,
    `against ${modelLabel}`,
    method.name ? `method ${method.name}${isNum(method.family_alpha ?? report.family_alpha) ? `, false-alarm probability ${fmt(method.family_alpha ?? report.family_alpha)} over the matrix` : ''}` : null,
    `finished ${fmtTime(job.finished_at)}`,
  ].filter(Boolean).join(' · ');
  const csv = $('#res-download-csv');
  csv.href = `${API}/datasets/${encodeURIComponent(meta.id)}/csv`;
  csv.setAttribute('download', `${meta.id}.csv`);
  clearError($('#rerun-error'));
  if (!state.rerunning) setStatus($('#rerun-status'), '');

  const flagged = report.flagged || [];
  const verdict = $('#res-verdict');
  verdict.className = `verdict ${flagged.length ? 'bad' : 'ok'}`;
  verdict.textContent = flagged.length
    ? `⚠ ${flagged.length === 1 ? 'One submodel contradicts' : `${flagged.length} submodels contradict`} the data: ${flagged.join(', ')}. ${report.consistency?.message && !report.consistency.consistent ? '' : ''}`
    : `✓ ${report.consistency?.message || 'No submodel contradicts the data.'}`;
  if (method.description) verdict.append(el('span', { class: 'method-desc', text: `Method: ${method.description}.` }));

  const prep = report.preparation;
  const offsets = (prep?.output_offsets || []).map((o) => `Offset of ${o.output}: ${fmt(o.offset, 4)}${o.unit ? ` ${o.unit}` : ''} (residual σ ${fmt(o.residual_std, 3)}): a bias of the operating point, not a submodel mismatch.`);
  // The file's own ym columns, when it has them, compared with the model's prediction: a
  // disagreement says the running controller does not use the model under test.
  const predictions = report.controller_predictions;
  const disagreements = predictions && predictions.agree === false
    ? (predictions.outputs || []).filter((o) => o.agrees === false).map((o) => `⚠ ${o.message}`)
    : [];
  $('#res-preparation').replaceChildren(...[...(prep?.summary || []), ...offsets, ...disagreements].map((text) => el('li', { text })));
  guarded($('#res-grid'), 'the submodel matrix', () => renderGrid(model, report, u, sim));
  guarded($('#res-improvement'), 'the improvement', () => renderImprovement(model, report, u));
  guarded($('#res-closed-loop'), 'the closed-loop comparison', () => renderClosedLoop(model, report, u));
  guarded($('#res-disturbances'), 'the noise and load steps', () => renderDisturbances(model, report, u));
  guarded($('#res-comparison'), 'the prediction comparison', () => renderComparison($('#res-comparison'), model, report, u));
  guarded($('#res-steps'), 'the step responses', () => renderStepResponses($('#res-steps'), model, report, u));
  guarded($('#res-findings'), 'the findings', () => renderFindings(model, report, u));
  guarded($('#res-tests'), "every submodel's test", () => renderTests(report));
  guarded($('#res-extended'), 'the extended model', () => renderExtended(model, report));
  guarded($('#res-paper'), "the paper's method", () => renderPaper($('#res-paper'), model, report, sim));
  guarded($('#res-series'), 'the time series', () => drawSeries($('#res-series'), model, state.result.plot, u));
}

/** @param {string} cause @param {any} perturbation @param {import('./types.js').Units} u @returns {string} */
function causeText(cause, perturbation, u) {
  switch (cause) {
    case 'gain': return `gain ×${fmt(factor(perturbation, 'gain'), 3)} (${signedPct(factor(perturbation, 'gain'))})`;
    case 'time_constant': return `time constant ×${fmt(factor(perturbation, 'tau'), 3)}`;
    case 'delay': {
      const d = addedDelay(perturbation);
      return `dead time ${d >= 0 ? '+' : '−'}${fmt(Math.abs(d), 3)} ${u.time}`;
    }
    case 'dynamics': return 'other dynamics (not first order)';
    default: return cause.replace(/_/g, ' ');
  }
}

/** @param {import('./types.js').Model} model @param {import('./types.js').Report} report @param {import('./types.js').Units} u @param {import('./types.js').Job | null} sim */
function renderGrid(model, report, u, sim) {
  const { p, m } = dims(model);
  const flagged = new Set(report.flagged || []);
  const tests = new Map(submodelTests(report).map((t) => [t.submodel, t]));
  const findings = new Map((report.findings || []).map((f) => [f.submodel, f]));
  const paper = paperBlocks(report.paper);
  const ruling = report.method?.name || 'structured';
  const others = otherVerdicts(ruling, tests, paper);
  const table = $('#res-grid');
  const head = el('tr', {}, el('th', { scope: 'col', text: 'output ← input' }),
    Array.from({ length: m }, (_, j) => el('th', { scope: 'col', text: withUnit(inputName(model, j), u.input(j)) })));
  const rows = Array.from({ length: p }, (_, i) => el('tr', {}, el('th', { scope: 'row', text: withUnit(outputName(model, i), u.output(i)) }),
    Array.from({ length: m }, (_, j) => {
      const name = subName(i, j);
      const test = tests.get(name);
      const finding = findings.get(name);
      const isFlagged = flagged.has(name);
      const untested = !isFlagged && (test ? test.tested === false : isZeroPath(model.submodels[i][j]));
      // "Cannot tell" is a verdict of its own: not contradicted, but the test could not have
      // seen a 20 % gain change, so the cell must not look consistent.
      const undecided = !isFlagged && !untested && test?.verdict === 'cannot_tell';
      const state = isFlagged ? 'flagged' : untested ? 'untested' : undecided ? 'undecided' : 'consistent';
      const word = isFlagged ? '⚠ Mismatch' : untested ? '– not tested (no path)'
        : undecided ? '? Cannot tell (too little excitation or too much noise)' : '✓ Consistent';
      const causes = finding?.causes?.length
        ? finding.causes.map((c) => el('span', { class: 'cause', text: causeText(c, finding.perturbation, u) }))
        : isFlagged ? el('span', { class: 'cause', text: 'cause not determined' }) : null;
      const stats = test && test.tested !== false
        ? el('span', { class: 'small', text: `F = ${fmt(test.statistic, 3)}, p ${fmtP(test.p_value).startsWith('<') ? '' : '= '}${fmtP(test.p_value)}` }) : null;
      const paperLines = paper.map((block) => {
        const s = block.submodels.find((x) => x.name === name);
        if (!s || !isNum(s.maxAbs)) return null;
        return el('span', { class: 'small', text: `paper, ${block.label}: max|r| ${fmt(s.maxAbs, 3)} ${s.flagged ? '> ' : '≤ '}${fmt(s.limitHigh, 3)}` });
      });
      const disagreements = untested ? [] : others.filter((o) => {
        const verdict = o.flags(name);
        return verdict !== undefined && verdict !== isFlagged;
      });
      const inj = injectedFor(sim, name);
      const step = report.step_responses?.some((r) => r.submodel === name) ? stepLink(name) : null;
      return el('td', {
        class: state, dataset: {
          submodel: name, flagged: String(isFlagged), injected: String(Boolean(inj)),
          ...(disagreements.length ? { disagree: disagreements.map((o) => o.key).join(' ') } : {}),
        },
      },
      el('span', { class: 'name', text: name }), ' ', el('span', { class: 'small', text: `${outputName(model, i)} ← ${inputName(model, j)}` }),
      el('span', { class: 'verdict-word', text: word }), causes, stats, paperLines,
      disagreements.map((o) => disagreementNote(o, name, isFlagged, ruling)), step,
      inj ? el('span', { class: 'inj', text: `◆ injected: ${describeMismatches({ mismatches: [inj] }).replace(`${name} `, '')}` }) : null);
    })));
  const alpha = fmt(report.method?.per_test_alpha ?? report.per_test_alpha, 2);
  const caption = ruling === 'structured' ? `Verdicts of the structured method, which rules: each submodel tested at the ${alpha} level`
    : `Verdicts of ${METHOD_LABELS[ruling] || ruling}, which rules (chosen in step 3); the structured method's F tests (each at the ${alpha} level) for comparison`;
  table.replaceChildren(el('caption', { text: caption }),
    el('thead', {}, head), el('tbody', {}, rows));
  const disagreeing = $$('#res-grid td[data-disagree]').length;
  $('#res-ruling').textContent = `The ruling verdicts are those of ${METHOD_LABELS[ruling] || ruling}${ruling === 'structured' ? ' (the default)' : ''}: `
    + 'the flagged submodels, the findings and the extended model follow them. The other methods are shown for comparison; '
    + (disagreeing ? `they disagree on ${disagreeing === 1 ? 'one submodel' : `${disagreeing} submodels`}, marked ≠.` : 'they agree on every submodel.');
}

/**
 * The verdicts of every method but the ruling one, each as a function of `Gij`: true
 * (flagged), false (not flagged) or undefined (not judged, or the method could not run).
 * @param {string} ruling @param {Map<string, any>} tests the structured tests by submodel
 * @param {ReturnType<typeof paperBlocks>} paper
 * @returns {{ key: string, label: string, flags: (name: string) => boolean | undefined }[]}
 */
function otherVerdicts(ruling, tests, paper) {
  const structured = { key: 'structured', label: 'the structured method', flags: (name) => (tests.get(name)?.tested === false ? undefined : tests.get(name)?.flagged) };
  const papers = paper.filter((block) => !block.error).map((block) => ({
    key: `paper_${block.label.toLowerCase()}`,
    label: `the paper's method (${block.label})`,
    flags: (name) => {
      const s = block.submodels.find((x) => x.name === name);
      // A correlation the method could not compute is no verdict of its.
      return s && (!s.status || s.status === 'computed') ? s.flagged : undefined;
    },
  }));
  return [structured, ...papers].filter((o) => o.key !== ruling);
}

// Why the methods can part, in words: the paper's flags a submodel when its correlation
// crosses the limits at any one lag, the structured method tests its parameters with one
// false-alarm rate for the whole matrix.
const WHY_PAPER = "The paper's method flags a submodel when the cross-correlation of its two decorrelated residuals leaves the limits at any one lag: "
  + 'with many lags per submodel a crossing can come by chance, and a mismatch elsewhere in the row can leak into it.';
const WHY_STRUCTURED = 'The structured method re-identifies each output row with every submodel free and tests each against the model, '
  + 'holding the whole matrix to one false-alarm rate.';

/**
 * The mark of a cell where another method parts from the ruling verdict: a symbol, the words
 * and, as a tooltip, why the two can differ.
 * @param {{ key: string, label: string }} other @param {string} name @param {boolean} rulingFlags @param {string} ruling
 */
function disagreementNote(other, name, rulingFlags, ruling) {
  const rulingLabel = METHOD_LABELS[ruling] || ruling;
  const text = rulingFlags
    ? `≠ ${other.label} does not flag ${name}; ${rulingLabel} does, and its verdict rules.`
    : `≠ ${other.label} flags ${name}; ${rulingLabel} does not, and its verdict rules.`;
  return el('span', {
    class: 'disagree', dataset: { disagreeWith: other.key },
    title: `${WHY_PAPER} ${WHY_STRUCTURED} The ruling method is chosen in step 3 (“Method”).`,
  }, text);
}

/** @param {number | undefined} modelValue @param {number | undefined} estimate @param {number | null | undefined} se @param {string} unit */
function estimateCell(modelValue, estimate, se, unit) {
  if (!isNum(estimate)) return el('td', { text: '—' });
  const uncertainty = isNum(se) ? ` ± ${fmt(se, 2)}` : '';
  return el('td', {}, `${fmt(modelValue)} → `, el('strong', { text: `${fmt(estimate)}${uncertainty}` }), unit ? ` ${unit}` : '');
}

/** @param {import('./types.js').Model} model @param {import('./types.js').Report} report @param {import('./types.js').Units} u */
function renderFindings(model, report, u) {
  const container = $('#res-findings');
  const findings = report.findings || [];
  if (!findings.length) {
    container.replaceChildren(el('p', { class: 'hint', text: 'No findings: no submodel was flagged.' }));
    return;
  }
  const rows = findings.map((f) => {
    const ij = parseSubName(f.submodel);
    const se = f.std_error;
    const mg = f.model?.gain, mt = f.model?.tau;
    const evidence = (f.evidence || []).map((e) => `${e.cause.replace(/_/g, ' ')}: p ${fmtP(e.p_value)}${e.significant ? ' (significant)' : ''}`).join('; ');
    const outUnit = ij ? u.output(ij[0]) : '';
    const inUnit = ij ? u.input(ij[1]) : '';
    const gainUnit = outUnit && inUnit ? `${outUnit} per ${inUnit}` : '';
    return el('tr', { dataset: { submodel: f.submodel } },
      el('th', { scope: 'row', text: f.submodel }),
      el('td', { class: 'text', text: (f.causes || []).map((c) => causeText(c, f.perturbation, u)).join('; ') || '—' }),
      estimateCell(mg, f.estimate?.gain, isNum(mg) && isNum(factor(se, 'gain')) ? Math.abs(mg) * factor(se, 'gain') : null, gainUnit),
      estimateCell(mt, f.estimate?.tau, isNum(mt) && isNum(factor(se, 'tau')) ? mt * factor(se, 'tau') : null, u.time),
      estimateCell(f.model?.delay, f.estimate?.delay, addedDelay(se), u.time),
      el('td', { class: 'text', text: evidence || '—' }));
  });
  container.replaceChildren(el('table', { class: 'data' },
    el('caption', { text: 'Model value → estimate ± standard error (re-identified on the estimation samples)' }),
    el('thead', {}, el('tr', {}, ['Submodel', 'Cause', 'Gain', 'Time constant', 'Dead time', 'Evidence (p per cause)'].map((h) => el('th', { scope: 'col', text: h })))),
    el('tbody', {}, rows)));
}

/** @param {import('./types.js').Report} report */
function renderTests(report) {
  const tests = submodelTests(report);
  const container = $('#res-tests');
  if (!tests.length) {
    container.replaceChildren(el('p', { class: 'hint', text: 'The report lists no per-submodel tests.' }));
    return;
  }
  const pm = (value, se, digits = 4) => `${fmt(value, digits)}${isNum(se) ? ` ± ${fmt(se, 2)}` : ''}`;
  const rows = tests.map((t) => {
    const detectable = t.detectable_gain_change_pct ?? (isNum(t.detectable_gain_change) ? 100 * t.detectable_gain_change : null);
    return el('tr', { class: t.flagged ? 'chosen' : '', dataset: { submodel: t.submodel } },
      el('th', { scope: 'row', text: t.submodel }),
      el('td', { class: 'text', text: t.tested === false ? '– not tested' : t.flagged ? '⚠ mismatch'
        : t.verdict === 'cannot_tell' ? '? cannot tell' : '✓ consistent' }),
      el('td', { text: t.tested === false ? '—' : `${fmt(t.statistic, 3)}${t.dof ? ` (${t.dof.join(', ')})` : ''}` }),
      el('td', { text: t.tested === false ? '—' : fmtP(t.p_value) }),
      el('td', { text: pm(factor(t.estimate, 'gain'), factor(t.std_error, 'gain')) }),
      el('td', { text: pm(factor(t.estimate, 'tau'), factor(t.std_error, 'tau')) }),
      el('td', { text: pm(addedDelay(t.estimate), addedDelay(t.std_error), 3) }),
      el('td', { text: isNum(detectable) ? `${fmt(detectable, 3)} %` : '—' }));
  });
  container.replaceChildren(el('table', { class: 'data' },
    el('caption', { text: 'F test of holding each submodel at the model’s value; estimates relative to the model (factor, factor, added dead time)' }),
    el('thead', {}, el('tr', {}, ['Submodel', 'Verdict', 'F (dof)', 'p', 'gain factor', 'τ factor', 'added dead time', 'smallest detectable gain change'].map((h) => el('th', { scope: 'col', text: h })))),
    el('tbody', {}, rows)));
}

/** @param {import('./types.js').Model} model @param {import('./types.js').Report} report */
function renderExtended(model, report) {
  const container = $('#res-extended');
  const ext = report.extended_model;
  if (!ext) {
    container.replaceChildren(el('p', { class: 'hint', text: 'The report has no extended model.' }));
    return;
  }
  const view = el('div');
  renderModelView(view, ext, model);
  const json = JSON.stringify(ext, null, 2);
  const { job } = state.result;
  container.replaceChildren(view,
    el('div', { class: 'row' }, el('button', {
      type: 'button', id: 'res-download-extended', class: 'secondary', text: 'Download the extended model (JSON)',
      'aria-describedby': 'res-extended-hint', onclick: () => saveJson(`${job.id}-extended-model.json`, ext),
    }), el('span', { id: 'res-extended-hint', class: 'hint', text: 'The same form the API takes as a model: use it as "model" of a request, or save it as a plant.' })),
    el('details', {}, el('summary', { text: 'Extended model as JSON' }),
      el('div', { class: 'row' }, el('button', {
        type: 'button', class: 'secondary', text: 'Copy JSON', onclick: async (e) => {
          try {
            await navigator.clipboard.writeText(json);
            e.target.textContent = 'Copied';
          } catch (err) {
            e.target.textContent = `Could not copy (${err.message}); select the text below`;
          }
        },
      }), el('button', { type: 'button', class: 'secondary', text: 'Use it as the model in step 1', onclick: () => adoptModel(ext) })),
      el('textarea', { rows: 8, readonly: true, 'aria-label': 'Extended model JSON', spellcheck: 'false' }, json)));
}

/** @param {import('./types.js').Model} model @param {import('./types.js').Report} report @param {import('./types.js').Units} u */
function renderImprovement(model, report, u) {
  const container = $('#res-improvement');
  const outputs = report.improvement?.outputs || [];
  if (!outputs.length) {
    container.replaceChildren(el('p', { class: 'hint', text: 'The report has no improvement figures.' }));
    return;
  }
  const svg = improvementChart(model, outputs, u);
  const held = report.improvement?.held_out;
  container.replaceChildren(el('div', { class: 'plot', dataset: { plot: 'improvement' } }, svg),
    held ? el('p', { class: 'hint', text: `Held-out samples ${held[0]}–${held[1] - 1}; the reduction is 100 · (before − after) / before.` }) : null);
}

/** Offers `value` as a JSON file called `name`, made in the page (no request). @param {string} name @param {unknown} value */
function saveJson(name, value) {
  const blob = new Blob([JSON.stringify(value, null, 2)], { type: 'application/json' });
  const url = URL.createObjectURL(blob);
  const a = el('a', { href: url, download: name });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}

function downloadReport() {
  const { job, report } = state.result;
  saveJson(`${job.id}-report.json`, { id: job.id, dataset_id: job.dataset_id, request: job.request, report });
}

export function wireResults() {
  $('#res-download-report').addEventListener('click', downloadReport);
  for (const button of /** @type {NodeListOf<HTMLElement>} */ (document.querySelectorAll('[data-zoom]'))) button.addEventListener('click', () => zoomSeries(button.dataset.zoom));
  // Resizing inside the observer's callback would re-trigger it in the same frame.
  let resizeFrame = 0;
  new ResizeObserver(() => {
    cancelAnimationFrame(resizeFrame);
    resizeFrame = requestAnimationFrame(() => {
      resizeSeries();
      resizeComparison();
      resizePreview();
    });
  }).observe($('#main'));
}
