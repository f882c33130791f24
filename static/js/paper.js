// @ts-check
// The paper's partial-correlation method in the results: the methods side by side, and per
// decorrelation structure the max |corr| matrix, the stem plots, the PPE tables by order and
// the chosen models' parameters (the paper's Figs. 3–5 and Tables 1–4).

import { el } from './dom.js';
import { fmt, isNum } from './format.js';
import { describeMismatches, dims, inputName, outputName, subName } from './models.js';
import { stemPlot } from './plots.js';
import { injectedFor, paperBlocks, submodelTests } from './report.js';

/**
 * Fills `container` with the paper's method for `report`; `sim` is the simulation that made
 * the data, when there is one, for the injected column.
 * @param {HTMLElement} container @param {import('./types.js').Model} model @param {import('./types.js').Report} report @param {import('./types.js').Job | null} sim
 */
export function renderPaper(container, model, report, sim) {
  const blocks = paperBlocks(report.paper);
  if (!blocks.length) {
    container.replaceChildren();
    return;
  }
  const { p, m } = dims(model);
  // The structured method's own verdicts are in its tests, whichever method chose `flagged`.
  const structured = new Map(submodelTests(report).map((t) => [t.submodel, t.flagged]));
  const chosen = report.method?.name || 'structured';
  const used = (name) => (chosen === name ? ' — its verdict is the report’s' : '');
  const names = Array.from({ length: p * m }, (_, k) => subName(Math.floor(k / m), k % m));
  const verdict = (on) => (on ? '⚠ flagged' : '✓ not flagged');
  const methodKey = (label) => `paper_${label.toLowerCase()}`;
  const injected = (name) => injectedFor(sim, name);
  const comparison = el('div', { class: 'scroll-x' }, el('table', { class: 'data', dataset: { table: 'methods' } },
    el('caption', { text: 'The methods side by side: which submodels each flags' }),
    el('thead', {}, el('tr', {}, el('th', { text: 'Submodel' }), el('th', { text: `structured${used('structured')}` }),
      blocks.map((b) => el('th', { text: `paper, ${b.label}${used(methodKey(b.label))}` })), sim ? el('th', { text: 'injected' }) : null)),
    el('tbody', {}, names.map((name) => el('tr', {},
      el('th', { scope: 'row', text: name }),
      el('td', { class: 'text', text: structured.has(name) ? verdict(structured.get(name)) : '—' }),
      blocks.map((b) => {
        if (b.error) return el('td', { class: 'text', text: 'could not run' });
        const s = b.submodels.find((x) => x.name === name);
        return el('td', { class: 'text', text: s ? `${verdict(s.flagged)} (max|r| ${fmt(s.maxAbs, 3)})` : '—' });
      }),
      sim ? el('td', { class: 'text', text: injected(name) ? `◆ ${describeMismatches({ mismatches: [injected(name)] })}` : '' }) : null)))));
  container.replaceChildren(el('h3', { text: "The paper's partial-correlation method" }), comparison, ...blocks.map((block, index) => {
    const section = el('section', { class: 'paper-block', dataset: { paper: block.label } });
    section.append(el('h3', { text: `The paper's partial-correlation method, ${block.label} decorrelation` }));
    if (block.error) {
      // Not a fault of the page: the method itself could not run on these data. Say why.
      section.append(el('p', { class: 'note', role: 'note', text: `⚠ The ${block.label} variant could not run on these data: ${block.error}` }));
      return section;
    }
    section.append(el('p', { class: 'hint', text: `Flagged by this method: ${block.flagged.length ? block.flagged.join(', ') : 'none'}. A submodel is flagged when its cross-correlation leaves the limits at any lag.` }));
    const edges = edgeChoices(block);
    if (edges.length) {
      const orders = block.label === 'FIR' ? 'FIR orders tried' : 'ARX orders tried';
      section.append(el('p', { class: 'note', role: 'note', dataset: { edgeOrders: edges.map((e) => e.name).join(' ') } },
        `⚠ ${edges.map((e) => `${e.name}: order ${e.order} is the ${e.end} of the orders tried (${e.range})`).join('; ')}. `
        + `A better order may lie beyond the range: widen “${orders}” under “The paper's method” in step 3 and analyse again.`));
    }
    // Max |corr| matrix.
    const byName = new Map(block.submodels.map((s) => [s.name, s]));
    section.append(el('div', { class: 'scroll-x' }, el('table', { class: 'data mm-grid' },
      el('caption', { text: 'max |corr(ε_u, ε_e)| over the lags, and the limit' }),
      el('thead', {}, el('tr', {}, el('th', { text: 'output ← input' }), Array.from({ length: m }, (_, j) => el('th', { text: inputName(model, j) })))),
      el('tbody', {}, Array.from({ length: p }, (_, i) => el('tr', {}, el('th', { text: outputName(model, i) }),
        Array.from({ length: m }, (_, j) => {
          const s = byName.get(subName(i, j));
          if (!s) return el('td', { class: 'untested', text: `${subName(i, j)}: —` });
          return el('td', { class: s.flagged ? 'flagged' : 'consistent', dataset: { submodel: s.name, flagged: String(s.flagged) } },
            el('span', { class: 'name', text: s.name }),
            el('span', { class: 'verdict-word', text: s.flagged ? '⚠ outside the limits' : '✓ within the limits' }),
            el('span', { class: 'small', text: `max|r| ${fmt(s.maxAbs, 3)}${isNum(s.lagOfMax) ? ` at lag ${s.lagOfMax}` : ''}; limit ±${fmt(s.limitHigh, 3)}` }),
            s.status && s.status !== 'computed' ? el('span', { class: 'small', text: String(s.status).replace(/_/g, ' ') }) : null);
        })))))));
    // Stem plots.
    section.append(el('h4', { text: 'Cross-correlation per submodel (cf. the paper’s Figs. 3–5)' }),
      el('div', { class: 'plots' }, block.submodels.map((s) => stemPlot(model, s))));
    // PPE and parameter tables.
    if (block.models.length) {
      // The first variant's tables open (the paper's Tables 1–2 are ARX); the others fold.
      section.append(el('details', { open: index === 0, dataset: { models: block.label } },
        el('summary', {}, el('h4', { class: 'inline-h', text: `Decorrelation models (${block.models.length}): PPE by order (cf. Tables 1 and 3) and the chosen models’ parameters (Tables 2 and 4)` })),
        el('div', { class: 'ppe-tables' }, block.models.map((mdl) => el('div', { class: 'scroll-x' }, ppeTable(mdl), parameterTable(mdl))))));
    }
    return section;
  }));
}

/**
 * The decorrelation models whose chosen order sits at an end of the orders tried: the top, or
 * the bottom when it is above 1 (nothing lies below order 1). A better order may lie beyond.
 * @param {{ models: any[] }} block
 * @returns {{ name: string, order: string, end: 'top' | 'bottom', range: string }[]}
 */
function edgeChoices(block) {
  return block.models.flatMap((mdl) => {
    const rows = mdl.rows || [];
    if (rows.length < 2 || !isNum(mdl.chosen)) return [];
    const [first, last] = [orderLabel(rows[0]), orderLabel(rows.at(-1))];
    const end = mdl.chosen === rows.length - 1 ? 'top' : mdl.chosen === 0 && first !== '1' ? 'bottom' : null;
    return end ? [{ name: mdl.name, order: orderLabel(rows[mdl.chosen]), end, range: `${first}–${last}` }] : [];
  });
}

/**
 * The paper's order: n for ARX [n n nk], m for FIR; the full [na nb nk] otherwise.
 * @param {any} row a sweep row @returns {string}
 */
function orderLabel(row) {
  const o = row.orders || row.order || row;
  if (typeof o === 'number') return String(o);
  if (isNum(o.n)) return String(o.n);
  if (isNum(o.m)) return String(o.m);
  const nb = Array.isArray(o.nb) ? o.nb : [o.nb];
  const nk = Array.isArray(o.nk) ? o.nk : [o.nk];
  const uniform = nb.every((b) => b === nb[0]);
  if (!isNum(o.na) || o.na === 0) return uniform ? String(nb[0]) : nb.join(' ');
  if (uniform && nb[0] === o.na) return String(o.na);
  return `[${o.na} ${nb.join(' ')} ${nk.filter(isNum).join(' ')}]`.replace(/ \]$/, ']');
}

/** @param {any} mdl a decorrelation model @returns {HTMLElement} */
function ppeTable(mdl) {
  const rows = mdl.rows;
  const cols = [
    ['ppe_simulation', 'PPE sim. %'], ['ppe_one_step', 'PPE 1-step %'], ['ppe', 'PPE %'],
  ].filter(([key]) => rows.some((r) => isNum(r[key])));
  const describe = mdl.target && mdl.target !== mdl.name ? ` (${mdl.target}${mdl.regressors.length ? ` from ${mdl.regressors.join(', ')}` : ''})`
    : mdl.regressors.length ? ` from ${mdl.regressors.join(', ')}` : '';
  return el('table', { class: 'data', dataset: { table: 'ppe', model: mdl.name } },
    el('caption', {}, el('strong', { text: mdl.name }), `${describe}; ★ the chosen order`),
    el('thead', {}, el('tr', {}, el('th', { text: mdl.rows.some((r) => (r.orders || r).na > 0) ? 'order n' : 'taps m' }),
      cols.map(([, h]) => el('th', { text: h })), el('th', { text: 'stable' }))),
    el('tbody', {}, rows.map((r, k) => el('tr', { class: k === mdl.chosen ? 'chosen' : '' },
      el('td', {}, orderLabel(r), k === mdl.chosen ? el('span', { class: 'star' }, ' ★', el('span', { class: 'sr-only', text: ' (chosen)' })) : null),
      cols.map(([key]) => el('td', { text: fmt(r[key], 4) })),
      el('td', { text: r.stable === undefined ? '—' : r.stable ? 'yes' : 'no' })))));
}

/**
 * The chosen model's polynomials, each coefficient under the power of q⁻¹ it multiplies
 * (B's first coefficient sits at the input delay nk).
 * @param {any} mdl a decorrelation model @returns {HTMLElement | null}
 */
function parameterTable(mdl) {
  const params = mdl.params;
  if (!params) return null;
  const a = params.a || params.A || [];
  const b = params.b || params.B || [];
  const nk = isNum(mdl.nk) ? mdl.nk : 0;
  const lines = [];
  if (a.length) lines.push(['A(q)', a, 0]);
  (Array.isArray(b[0]) ? b : b.length ? [b] : []).forEach((coeffs, k) => lines.push([`B(q), ${mdl.regressors[k] ?? `input ${k + 1}`}`, coeffs, nk]));
  if (!lines.length) return null;
  const length = Math.max(...lines.map(([, c, shift]) => c.length + shift));
  // One row per power of q⁻¹: long FIR models stay narrow.
  return el('table', { class: 'data', dataset: { table: 'parameters', model: mdl.name } },
    el('caption', { text: `${mdl.name}: the chosen model (order ${isNum(mdl.chosen) && mdl.rows[mdl.chosen] ? orderLabel(mdl.rows[mdl.chosen]) : '?'})` }),
    el('thead', {}, el('tr', {}, el('th', { text: 'power' }), lines.map(([name]) => el('th', { text: name })))),
    el('tbody', {}, Array.from({ length }, (_, k) => el('tr', {},
      el('th', {}, 'q', el('sup', { text: k ? `−${k}` : '0' })),
      lines.map(([, coeffs, shift]) => el('td', { text: k >= shift && k - shift < coeffs.length ? fmt(coeffs[k - shift], 4) : '' }))))));
}
