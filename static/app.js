// mpmscope dashboard: the whole workflow (model → data → analysis → results) over the JSON
// API alone. Plain JavaScript, no build step; uPlot (vendored) draws the time series, SVG the
// rest. Every failure is shown where it happened, with the API's code, message and field.
'use strict';
(() => {
  const API = '/api/v1';
  const SVGNS = 'http://www.w3.org/2000/svg';
  // Okabe–Ito colours: distinguishable with the common colour-vision deficiencies.
  const COLOURS = ['#0072B2', '#E69F00', '#009E73', '#CC79A7', '#D55E00', '#56B4E9', '#000000', '#F0E442'];
  const FAILURE_STATES = new Set(['failed']);
  const DONE_STATES = new Set(['succeeded', 'failed']);

  // ---------------------------------------------------------------- small helpers

  const $ = (selector, root = document) => root.querySelector(selector);
  const $$ = (selector, root = document) => Array.from(root.querySelectorAll(selector));

  /** Element builder: attrs may hold class, text, html-free children, dataset, on<event>. */
  function el(tag, attrs = {}, ...children) {
    const node = document.createElement(tag);
    applyAttrs(node, attrs);
    appendAll(node, children);
    return node;
  }

  function svgEl(tag, attrs = {}, ...children) {
    const node = document.createElementNS(SVGNS, tag);
    applyAttrs(node, attrs);
    appendAll(node, children);
    return node;
  }

  function applyAttrs(node, attrs) {
    for (const [key, value] of Object.entries(attrs || {})) {
      if (value === undefined || value === null || value === false) continue;
      if (key === 'text') node.textContent = value;
      else if (key === 'dataset') Object.assign(node.dataset, value);
      else if (key.startsWith('on') && typeof value === 'function') node.addEventListener(key.slice(2), value);
      else node.setAttribute(key, value === true ? '' : String(value));
    }
  }

  function appendAll(node, children) {
    for (const child of children.flat(Infinity)) {
      if (child === null || child === undefined || child === false) continue;
      node.append(child instanceof Node ? child : document.createTextNode(String(child)));
    }
  }

  const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));
  const clone = (value) => JSON.parse(JSON.stringify(value));
  const sameList = (a, b) => Array.isArray(a) && Array.isArray(b) && a.length === b.length && a.every((x, i) => x === b[i]);
  const isNum = (x) => typeof x === 'number' && Number.isFinite(x);
  const minus = (text) => text.replace(/^-/, '−').replace(/e-/, 'e−');

  /** Four significant digits, exponent form for very large or small magnitudes. */
  function fmt(x, digits = 4) {
    if (!isNum(x)) return '—';
    if (x === 0) return '0';
    const a = Math.abs(x);
    if (a >= 1e5 || a < 1e-3) return minus(x.toExponential(Math.max(digits - 2, 1)));
    let s = x.toPrecision(digits);
    if (s.includes('e')) s = String(Number(s));
    if (s.includes('.')) s = s.replace(/0+$/, '').replace(/\.$/, '');
    return minus(s);
  }

  /** p-values: double precision cannot tell values below ~1e-15 apart from 0 in 1 − cdf. */
  function fmtP(p) {
    if (!isNum(p)) return '—';
    if (p < 1e-15) return '< 1e−15';
    if (p < 1e-3) return minus(p.toExponential(1));
    return p.toFixed(3);
  }

  function fmtPct(x) {
    if (!isNum(x)) return '—';
    if (x > 99.99 && x < 100) return '> 99.99 %';
    const digits = Math.abs(x) >= 10 ? 1 : 2;
    return `${minus(x.toFixed(digits))} %`;
  }

  function signedPct(factor) {
    const pct = (factor - 1) * 100;
    const text = Math.abs(pct) >= 10 ? pct.toFixed(1) : pct.toFixed(2);
    return `${pct >= 0 ? '+' : '−'}${text.replace('-', '')} %`;
  }

  function fmtTime(iso) {
    if (!iso) return '—';
    const d = new Date(iso);
    return Number.isNaN(d.getTime()) ? iso : d.toLocaleString(undefined, { dateStyle: 'short', timeStyle: 'medium' });
  }

  // ---------------------------------------------------------------- the API

  class ApiError extends Error {
    constructor(status, code, message, field) {
      super(message);
      this.status = status;
      this.code = code;
      this.field = field || null;
    }
  }

  async function api(path, { method = 'GET', json, body, text = false } = {}) {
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

  /** Polls a job until it is done; `onProgress(job)` sees every state. Fails with the job's error. */
  async function waitForJob(kind, id, onProgress) {
    let delay = 150;
    for (;;) {
      const job = await api(`/${kind}/${encodeURIComponent(id)}`);
      onProgress?.(job);
      if (DONE_STATES.has(job.status)) {
        if (FAILURE_STATES.has(job.status)) {
          const e = job.error || {};
          throw new ApiError(0, e.code || 'job_failed', e.message || `the ${kind} job failed`, e.field);
        }
        return job;
      }
      await sleep(delay);
      delay = Math.min(delay * 1.5, 1000);
    }
  }

  // ---------------------------------------------------------------- errors on the page

  function showError(box, error, context) {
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

  function clearError(box) {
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

  function setStatus(node, text) {
    node.textContent = text;
  }

  window.addEventListener('error', (event) => showError($('#app-error'), event.error || new Error(event.message), 'Unexpected fault'));
  window.addEventListener('unhandledrejection', (event) => {
    const reason = event.reason instanceof Error ? event.reason : new Error(String(event.reason));
    showError($('#app-error'), reason, 'Unexpected fault');
  });

  // ---------------------------------------------------------------- models, names and units

  // Presets whose physical units are known (matched by their channel names).
  const KNOWN_UNITS = [
    { inputs: ['R', 'S'], outputs: ['XD', 'XB'], time: 'min', inputUnits: ['lb/min', 'lb/min'], outputUnits: ['wt %', 'wt %'] },
    { inputs: ['R', 'S', 'P'], outputs: ['XD', 'XS', 'T19'], time: 'min', inputUnits: [], outputUnits: [] },
  ];

  function unitsFor(model) {
    const given = model?.units;
    const known = model && KNOWN_UNITS.find((k) => sameList(k.inputs, model.inputs) && sameList(k.outputs, model.outputs));
    return {
      time: given?.time || (known ? known.time : 'time units'),
      input: (j) => given?.inputs?.[j] || (known && known.inputUnits[j]) || '',
      output: (i) => given?.outputs?.[i] || (known && known.outputUnits[i]) || '',
    };
  }

  const inputName = (model, j) => model?.inputs?.[j] || `u${j + 1}`;
  const outputName = (model, i) => model?.outputs?.[i] || `y${i + 1}`;
  const subName = (i, j) => (i < 9 && j < 9 ? `G${i + 1}${j + 1}` : `G${i + 1}_${j + 1}`);
  const dims = (model) => ({ p: model.submodels.length, m: model.submodels[0]?.length ?? 0 });
  const withUnit = (name, unit) => (unit ? `${name} (${unit})` : name);

  function parseSubName(name) {
    const m = /^G(\d)(\d)$/i.exec(name) || /^G(\d+)_(\d+)$/i.exec(name);
    return m ? [Number(m[1]) - 1, Number(m[2]) - 1] : null;
  }

  /** A submodel as text: K·e^(−θs)/(τs+1) or num/den. */
  function submodelText(sub, timeUnit) {
    if (!sub) return '—';
    if (sub.num || sub.den) {
      const poly = (c) => (c || []).map((x, k, all) => {
        const power = all.length - 1 - k;
        return `${fmt(x)}${power > 1 ? `s^${power}` : power === 1 ? 's' : ''}`;
      }).join(' + ');
      const delay = isNum(sub.delay) && sub.delay !== 0 ? ` · e^(−${fmt(sub.delay)}s)` : '';
      return `(${poly(sub.num)}) / (${poly(sub.den)})${delay}`;
    }
    if (!sub.gain) return 'no path (0)';
    const delay = isNum(sub.delay) && sub.delay !== 0 ? `, dead time ${fmt(sub.delay)} ${timeUnit}` : '';
    return `K ${fmt(sub.gain)}, τ ${fmt(sub.tau ?? 0)} ${timeUnit}${delay}`;
  }

  /** The model a reference names (a preset or stored plant) or the inline model itself. */
  async function resolveModel(ref) {
    if (ref && typeof ref === 'object') return ref;
    const known = S.plants.find((p) => p.name === ref);
    if (known) return known.model;
    const plant = await api(`/plants/${encodeURIComponent(ref)}`);
    return plant.model;
  }

  /** The true plant of a simulation request, as the service builds it: the plant, with each
   * mismatched submodel replaced by the model's submodel perturbed (gain ×, every time constant
   * ×, dead time +). Mirrors `Submodel::perturbed`. */
  function truePlant(plant, model, mismatches) {
    const result = clone(plant);
    for (const mm of mismatches || []) {
      const ij = parseSubName(mm.submodel);
      if (!ij) throw new Error(`cannot read the submodel name ${mm.submodel}`);
      const [i, j] = ij;
      const sub = clone(model.submodels[i][j]);
      const g = mm.gain ?? 1, f = mm.tau ?? 1, d = mm.delay ?? 0;
      if (sub.num || sub.den) {
        const scaled = (c) => c.map((x, k) => x * f ** (c.length - 1 - k));
        sub.num = scaled(sub.num).map((x) => x * g);
        sub.den = scaled(sub.den);
        sub.delay = (sub.delay ?? 0) + d;
      } else if (sub.gain) {
        sub.gain *= g;
        sub.tau = (sub.tau ?? 0) * f;
        sub.delay = (sub.delay ?? 0) + d;
      }
      result.submodels[i][j] = sub;
    }
    return result;
  }

  // ---------------------------------------------------------------- state

  const S = {
    plants: [],
    schema: null,
    modelRef: 'wood-berry', // a plant name or an inline model: what requests send
    model: null, // the model JSON in use (for sizes, names, units)
    custom: null, // the model being entered
    dataset: null, // DatasetMeta of the data to analyse
    datasetSim: null, // the simulation view that produced it, when simulated
    csvFile: null,
    csvColumns: [],
    result: null, // { view, report, meta, sim, model, series }
    plots: [],
    prepPlots: [],
    zoomSyncing: false,
    rerunning: false,
  };

  // ---------------------------------------------------------------- tabs (ARIA, arrow keys)

  function setupTabs(tablist, onChange) {
    const tabs = $$('[role="tab"]', tablist);
    const select = (tab) => {
      for (const t of tabs) {
        const on = t === tab;
        t.setAttribute('aria-selected', String(on));
        t.tabIndex = on ? 0 : -1;
        document.getElementById(t.getAttribute('aria-controls')).hidden = !on;
      }
      onChange?.(tab);
    };
    tablist.addEventListener('click', (e) => {
      const tab = e.target.closest('[role="tab"]');
      if (tab) select(tab);
    });
    tablist.addEventListener('keydown', (e) => {
      const index = tabs.indexOf(document.activeElement);
      if (index < 0) return;
      const step = { ArrowRight: 1, ArrowLeft: -1, Home: -index, End: tabs.length - 1 - index }[e.key];
      if (step === undefined) return;
      e.preventDefault();
      const next = tabs[(index + step + tabs.length) % tabs.length];
      next.focus();
      select(next);
    });
    return select;
  }

  // ---------------------------------------------------------------- 1. the model

  async function loadPlants(selectName) {
    const list = await api('/plants');
    S.plants = list.items;
    const select = $('#preset-select');
    const current = selectName ?? select.value ?? 'wood-berry';
    select.replaceChildren();
    const groups = [['preset', 'Presets'], ['user', 'Stored plants']];
    for (const [kind, label] of groups) {
      const items = S.plants.filter((p) => p.kind === kind);
      if (!items.length) continue;
      select.append(el('optgroup', { label }, items.map((p) => el('option', { value: p.name, text: p.name }))));
    }
    select.value = S.plants.some((p) => p.name === current) ? current : (S.plants[0]?.name ?? '');
    if ($('input[name="model-source"]:checked').value === 'preset') usePreset();
  }

  function usePreset() {
    const plant = S.plants.find((p) => p.name === $('#preset-select').value);
    if (!plant) return;
    const model = plant.model;
    const { p, m } = dims(model);
    const u = unitsFor(model);
    const names = `${model.outputs?.join(', ') || 'y1…'} ← ${model.inputs?.join(', ') || 'u1…'}`;
    setStatus($('#preset-desc'), `${plant.description ? `${plant.description} · ` : ''}${p} outputs × ${m} inputs (${names}), Ts = ${fmt(model.ts)} ${u.time}.`);
    setModel(plant.name, model);
  }

  function setModel(ref, model) {
    const previous = S.model;
    S.modelRef = ref;
    S.model = model;
    renderModelView($('#model-view'), model);
    const resized = !previous || dims(previous).p !== dims(model).p || dims(previous).m !== dims(model).m ||
      !sameList(previous.inputs, model.inputs) || !sameList(previous.outputs, model.outputs);
    if (resized) {
      renderMismatchTable();
      renderSimAdvanced();
    }
    updateDataCurrent();
  }

  function renderModelView(container, model, original) {
    const u = unitsFor(model);
    const { p, m } = dims(model);
    const head = el('tr', {}, el('th', { scope: 'col', text: 'output ← input' }),
      Array.from({ length: m }, (_, j) => el('th', { scope: 'col', text: withUnit(inputName(model, j), u.input(j)) })));
    const rows = model.submodels.map((row, i) => el('tr', {},
      el('th', { scope: 'row', text: withUnit(outputName(model, i), u.output(i)) }),
      row.map((sub, j) => {
        const before = original?.submodels?.[i]?.[j];
        const changed = before && JSON.stringify(before) !== JSON.stringify(sub);
        return el('td', { class: `text${changed ? ' changed' : ''}`, dataset: { submodel: subName(i, j) } },
          el('strong', { text: `${subName(i, j)} ` }), submodelText(sub, u.time),
          changed ? el('span', { class: 'small' }, el('br'), `was ${submodelText(before, u.time)}`) : null);
      })));
    container.replaceChildren(el('table', { class: 'data grid-table' },
      el('caption', { text: `Ts = ${fmt(model.ts)} ${u.time}; ${p} × ${m} submodels` }),
      el('thead', {}, head), el('tbody', {}, rows)));
  }

  // -- entering a model

  function startCustom() {
    S.custom = clone(S.model || { ts: 1, submodels: [[{ gain: 1, tau: 1, delay: 0 }]] });
    $('#model-json').value = JSON.stringify(S.custom, null, 2);
    renderCustomTable();
    checkCustom();
  }

  function renderCustomTable() {
    const model = S.custom;
    const { p, m } = dims(model);
    $('#model-n-out').value = p;
    $('#model-n-in').value = m;
    $('#model-ts').value = model.ts;
    $('#model-inputs').value = (model.inputs || []).join(', ');
    $('#model-outputs').value = (model.outputs || []).join(', ');
    const table = $('#model-table');
    const caption = table.querySelector('caption');
    const head = el('tr', {}, el('th', { text: '' }), Array.from({ length: m }, (_, j) => el('th', { scope: 'col', text: inputName(model, j) })));
    const body = model.submodels.map((row, i) => el('tr', {}, el('th', { scope: 'row', text: outputName(model, i) }),
      row.map((sub, j) => {
        const path = `submodels[${i}][${j}]`;
        if (sub.num || sub.den) {
          return el('td', { dataset: { path } }, el('span', { text: `${subName(i, j)}: rational (${submodelText(sub, '')}); edit it in the JSON tab` }));
        }
        const field = (key, label, value) => el('label', {}, label, el('input', {
          type: 'number', step: 'any', value: value ?? (key === 'gain' ? 0 : 0), dataset: { path: `${path}.${key}`, i, j, key },
          'aria-label': `${subName(i, j)} ${label}`,
        }));
        return el('td', {}, el('div', { class: 'cell' },
          el('span', { class: 'tag', text: subName(i, j) }),
          field('gain', 'gain K', sub.gain), field('tau', 'τ', sub.tau), field('delay', 'dead time', sub.delay)));
      })));
    table.replaceChildren(caption, el('thead', {}, head), el('tbody', {}, body));
  }

  function splitNames(text) {
    const names = text.split(',').map((s) => s.trim()).filter(Boolean);
    return names.length ? names : undefined;
  }

  function customFromTable(event) {
    const model = S.custom;
    const target = event.target;
    if (target.dataset.key) {
      const { i, j, key } = target.dataset;
      const value = target.valueAsNumber;
      model.submodels[i][j][key] = Number.isNaN(value) ? null : value;
    } else if (target.id === 'model-n-out' || target.id === 'model-n-in') {
      const p = Math.max(1, Math.min(9, $('#model-n-out').valueAsNumber || 1));
      const m = Math.max(1, Math.min(9, $('#model-n-in').valueAsNumber || 1));
      model.submodels = Array.from({ length: p }, (_, i) => Array.from({ length: m }, (_, j) =>
        model.submodels[i]?.[j] ?? { gain: i === j ? 1 : 0, tau: 1, delay: 0 }));
      for (const key of ['inputs', 'outputs']) {
        const n = key === 'inputs' ? m : p;
        if (model[key]) model[key] = Array.from({ length: n }, (_, k) => model[key][k] ?? `${key[0]}${k + 1}`);
      }
      renderCustomTable();
    } else if (target.id === 'model-ts') {
      model.ts = target.valueAsNumber;
    } else if (target.id === 'model-inputs') {
      model.inputs = splitNames(target.value);
    } else if (target.id === 'model-outputs') {
      model.outputs = splitNames(target.value);
    }
    // {"gain":0} is the wire form of "no path".
    for (const row of model.submodels) {
      row.forEach((sub, j) => {
        if (!sub.num && !sub.den && sub.gain === 0) row[j] = { gain: 0 };
      });
    }
    $('#model-json').value = JSON.stringify(model, null, 2);
    checkCustom();
  }

  let jsonTimer = 0;
  function customFromJson() {
    clearTimeout(jsonTimer);
    jsonTimer = setTimeout(() => {
      const text = $('#model-json').value;
      let parsed;
      try {
        parsed = JSON.parse(text);
      } catch (e) {
        $('#model-json').classList.add('invalid');
        showError($('#model-error'), new ApiError(0, 'invalid_json', `the JSON does not parse: ${e.message}`, null));
        return;
      }
      S.custom = parsed;
      if (checkCustom()) renderCustomTable();
    }, 250);
  }

  /** Shape checks that need no service; the service's own checks run on save and on use. */
  function checkCustom() {
    const model = S.custom;
    const problem = (() => {
      if (!model || typeof model !== 'object' || Array.isArray(model)) return ['model', 'a model is an object {"ts", "submodels"}'];
      if (!isNum(model.ts) || model.ts <= 0) return ['model.ts', 'ts (the sample time) must be a positive number'];
      if (!Array.isArray(model.submodels) || !model.submodels.length) return ['model.submodels', 'submodels must be a list of rows, one per output'];
      const m = Array.isArray(model.submodels[0]) ? model.submodels[0].length : 0;
      for (const [i, row] of model.submodels.entries()) {
        if (!Array.isArray(row) || !row.length || row.length !== m) return [`model.submodels[${i}]`, `every row needs the same number (${m || '≥ 1'}) of submodels`];
        for (const [j, sub] of row.entries()) {
          if (!sub || typeof sub !== 'object') return [`model.submodels[${i}][${j}]`, 'a submodel is an object'];
          for (const key of ['gain', 'tau', 'delay']) {
            if (key in sub && !isNum(sub[key])) return [`model.submodels[${i}][${j}].${key}`, `${subName(i, j)}: ${key} must be a number`];
          }
        }
      }
      return null;
    })();
    $$('#model-table .invalid, #model-json.invalid').forEach((n) => n.classList.remove('invalid'));
    if (problem) {
      markModelField(problem[0]);
      showError($('#model-error'), new ApiError(0, 'invalid_model', problem[1], problem[0]));
      return false;
    }
    clearError($('#model-error'));
    setStatus($('#model-status'), 'The model is used inline by the next simulation and analysis; save it to reuse it by name.');
    setModel(clone(model), clone(model));
    return true;
  }

  function markModelField(field) {
    const path = (field || '').replace(/^model\./, '');
    const input = path && $(`#model-table [data-path="${CSS.escape(path)}"]`);
    if (input) input.classList.add('invalid');
    else $('#model-json').classList.add('invalid');
  }

  async function saveCustom() {
    const name = $('#model-name').value.trim();
    clearError($('#model-error'));
    if (!name) {
      $('#model-name').focus();
      showError($('#model-error'), new ApiError(0, 'missing_field', 'give the model a name to save it under', 'name'));
      return;
    }
    try {
      await api('/plants', { method: 'POST', json: { name, model: S.custom } });
      $$('input[name="model-source"]').forEach((r) => { r.checked = r.value === 'preset'; });
      $('#custom-model').hidden = true;
      $('#preset-wrap').hidden = false;
      await loadPlants(name);
      setStatus($('#model-status'), `The service accepted the model and stored it as “${name}”.`);
    } catch (e) {
      if (e.field) markModelField(e.field);
      showError($('#model-error'), e, 'The service refused the model');
    }
  }

  // ---------------------------------------------------------------- 2a. simulation

  const MM_KEYS = [['gain', 'gain ×', 1], ['tau', 'τ ×', 1], ['delay', 'dead time +', 0]];

  function renderMismatchTable() {
    const model = S.model;
    const { p, m } = dims(model);
    const u = unitsFor(model);
    const table = $('#mismatch-table');
    const caption = table.querySelector('caption');
    const head = el('tr', {}, el('th', { text: 'output ← input' }),
      Array.from({ length: m }, (_, j) => el('th', { scope: 'col', text: inputName(model, j) })));
    const body = Array.from({ length: p }, (_, i) => el('tr', {}, el('th', { scope: 'row', text: outputName(model, i) }),
      Array.from({ length: m }, (_, j) => {
        const zero = isZeroPath(model.submodels[i][j]);
        const inputs = MM_KEYS.map(([key, label, value]) => el('label', {},
          key === 'delay' ? `${label} (${u.time})` : label,
          el('input', {
            type: 'number', step: key === 'delay' ? '0.5' : '0.01', value, id: `mm-${i + 1}-${j + 1}-${key}`,
            min: key === 'tau' ? '0.01' : null, dataset: { i, j, key, default: value }, disabled: zero,
            'aria-label': `${subName(i, j)} ${label}${key === 'delay' ? ` (${u.time})` : ''}`,
          })));
        return el('td', { dataset: { submodel: subName(i, j) } }, el('div', { class: 'cell' },
          el('span', { class: 'tag', text: zero ? `${subName(i, j)} (no path)` : subName(i, j) }), inputs));
      })));
    table.replaceChildren(caption, el('thead', {}, head), el('tbody', {}, body));
    markMismatches();
  }

  const isZeroPath = (sub) => !sub || (!sub.num && !sub.den && !sub.gain);

  function markMismatches() {
    for (const td of $$('#mismatch-table td[data-submodel]')) {
      const changed = $$('input', td).some((input) => input.value !== '' && Number(input.value) !== Number(input.dataset.default));
      td.classList.toggle('changed', changed);
      const tag = $('.tag', td);
      tag.textContent = `${td.dataset.submodel}${changed ? ' ◆ mismatch' : ''}`;
    }
  }

  function collectMismatches() {
    const out = [];
    for (const td of $$('#mismatch-table td[data-submodel]')) {
      const entry = { submodel: td.dataset.submodel };
      let changed = false;
      for (const input of $$('input', td)) {
        const value = input.valueAsNumber;
        if (Number.isNaN(value)) throw fieldProblem(input, `${td.dataset.submodel}: the ${input.dataset.key} value is empty or not a number`);
        if (value !== Number(input.dataset.default)) {
          entry[input.dataset.key] = value;
          changed = true;
        }
      }
      if (changed) out.push(entry);
    }
    return out;
  }

  function fieldProblem(input, message) {
    input.classList.add('invalid');
    input.focus();
    return new ApiError(0, 'invalid_value', message, input.id);
  }

  /** The paper's defaults for a 2×2; the service's generic ones otherwise (MpcSettings::for_size). */
  function simDefaults(model) {
    const { p, m } = dims(model);
    const paper = p === 2 && m === 2;
    return {
      sigma: paper ? [0.001, 0.0001] : Array(p).fill(0.001),
      band: 0.004,
      levels: paper ? [[-3, 3], [-0.3, 0.3]] : Array.from({ length: p }, () => [-1, 1]),
      prediction_horizon: 30,
      control_horizon: 20,
      input_weights: Array(m).fill(0),
      input_rate_weights: Array(m).fill(0.1),
      output_weights: paper ? [1.5, 1] : Array(p).fill(1),
      input_rate_bounds: Array.from({ length: m }, () => [-10, 10]),
      output_bounds: paper ? [[-96, 4], [-0.5, 99.5]] : Array.from({ length: p }, () => [null, null]),
      slack_weight: 1e5,
    };
  }

  /** A feed step of 0.05 lb/min moves XD by about 0.19 wt %; a random walk of σ 0.001 per
   * sample drifts about as far over the paper's 2000 samples. */
  const DIST_SIZES = { steps: 0.05, random_walk: 0.001 };

  function renderSimAdvanced() {
    const model = S.model;
    const d = simDefaults(model);
    const u = unitsFor(model);
    const { p, m } = dims(model);
    const num = (id, value, label, extra = {}) => el('label', {}, label,
      el('input', { type: 'number', step: 'any', id, value: value ?? '', class: 'num-m', placeholder: extra.placeholder, min: extra.min }));
    const pair = (id, [lo, hi], label) => el('label', {}, label, el('span', { class: 'pair' },
      el('input', { type: 'number', step: 'any', id: `${id}-lo`, value: lo ?? '', placeholder: '−∞', 'aria-label': `${label} low` }),
      '…',
      el('input', { type: 'number', step: 'any', id: `${id}-hi`, value: hi ?? '', placeholder: '+∞', 'aria-label': `${label} high` })));
    const outLabel = (i) => withUnit(outputName(model, i), u.output(i));
    const inLabel = (j) => withUnit(inputName(model, j), u.input(j));
    $('#sim-advanced').replaceChildren(
      el('fieldset', {}, el('legend', { text: 'Output noise (white, σ)' }),
        Array.from({ length: p }, (_, i) => num(`sim-sigma-${i + 1}`, d.sigma[i], `σ ${outLabel(i)}`, { min: 0 })),
        num('sim-colour', null, 'colouring pole a (blank: white)', { placeholder: 'white' })),
      el('fieldset', {}, el('legend', { text: 'Unmeasured disturbance (Wood-Berry feed paths; 2×2 plants)' }),
        el('label', {}, 'kind', el('select', {
          id: 'sim-dist-kind', disabled: !(p === 2 && m === 2),
          onchange: (e) => { $('#sim-dist-size').value = DIST_SIZES[e.target.value] ?? ''; },
        }, el('option', { value: '', text: 'none' }), el('option', { value: 'steps', text: 'step' }),
        el('option', { value: 'random_walk', text: 'random walk' }))),
        num('sim-dist-size', DIST_SIZES.steps, 'size (step) or σ per sample (random walk)'),
        num('sim-dist-at', Math.floor(Number($('#sim-n').value) / 2) || 0, 'step at sample', { min: 0 })),
      el('fieldset', {}, el('legend', { text: 'Setpoints: PRBS' }),
        num('sim-band', d.band, 'band [0 b] (0.004: each level held 250 samples)', { min: 0 }),
        Array.from({ length: p }, (_, i) => pair(`sim-level-${i + 1}`, d.levels[i], `levels ${outLabel(i)}`))),
      el('fieldset', {}, el('legend', { text: 'MPC horizons and weights' }),
        num('mpc-ph', d.prediction_horizon, 'prediction horizon (samples)', { min: 1 }),
        num('mpc-ch', d.control_horizon, 'control horizon (samples)', { min: 1 }),
        Array.from({ length: m }, (_, j) => num(`mpc-wu-${j + 1}`, d.input_weights[j], `input weight ${inputName(model, j)}`)),
        Array.from({ length: m }, (_, j) => num(`mpc-wdu-${j + 1}`, d.input_rate_weights[j], `input-rate weight ${inputName(model, j)}`)),
        Array.from({ length: p }, (_, i) => num(`mpc-wy-${i + 1}`, d.output_weights[i], `output weight ${outputName(model, i)}`)),
        num('mpc-slack', d.slack_weight, 'output-bound violation penalty', { min: 0 })),
      el('fieldset', {}, el('legend', { text: 'MPC bounds (deviation variables; blank: none)' }),
        Array.from({ length: m }, (_, j) => pair(`mpc-du-${j + 1}`, d.input_rate_bounds[j], `input rate ${inLabel(j)} per sample`)),
        Array.from({ length: p }, (_, i) => pair(`mpc-y-${i + 1}`, d.output_bounds[i], `output ${outLabel(i)}`))),
    );
  }

  function readNumber(id, { optional = false } = {}) {
    const input = document.getElementById(id);
    const value = input.valueAsNumber;
    if (Number.isNaN(value)) {
      if (optional) return null;
      throw fieldProblem(input, `${input.closest('label')?.firstChild?.textContent?.trim() || id} is empty or not a number`);
    }
    return value;
  }

  function simulationRequest() {
    const { p, m } = dims(S.model);
    $$('#panel-sim .invalid').forEach((n) => n.classList.remove('invalid'));
    const range = (n, f) => Array.from({ length: n }, (_, k) => f(k + 1));
    const bounds = (id) => [readNumber(`${id}-lo`, { optional: true }), readNumber(`${id}-hi`, { optional: true })];
    const request = {
      plant: S.modelRef,
      mismatches: collectMismatches(),
      n_samples: readNumber('sim-n'),
      seed: readNumber('sim-seed'),
      noise: { sigma: range(p, (i) => readNumber(`sim-sigma-${i}`)) },
      setpoints: { band: readNumber('sim-band'), levels: range(p, (i) => [readNumber(`sim-level-${i}-lo`), readNumber(`sim-level-${i}-hi`)]) },
      mpc: {
        prediction_horizon: readNumber('mpc-ph'),
        control_horizon: readNumber('mpc-ch'),
        input_weights: range(m, (j) => readNumber(`mpc-wu-${j}`)),
        input_rate_weights: range(m, (j) => readNumber(`mpc-wdu-${j}`)),
        output_weights: range(p, (i) => readNumber(`mpc-wy-${i}`)),
        input_rate_bounds: range(m, (j) => bounds(`mpc-du-${j}`)),
        output_bounds: range(p, (i) => bounds(`mpc-y-${i}`)),
        slack_weight: readNumber('mpc-slack'),
      },
    };
    const kind = $('#sim-dist-kind').value;
    if (kind === 'steps') request.disturbance = { signal: { kind, steps: [{ at: readNumber('sim-dist-at'), size: readNumber('sim-dist-size') }] } };
    if (kind === 'random_walk') request.disturbance = { signal: { kind, sigma: readNumber('sim-dist-size') } };
    const colour = readNumber('sim-colour', { optional: true });
    if (colour !== null) request.noise.colour = colour;
    const name = $('#sim-name').value.trim();
    if (name) request.name = name;
    return request;
  }

  /** Puts the service's field path (`mismatches[0].gain`, `mpc.prediction_horizon`) on the input. */
  function markSimField(field) {
    if (!field) return;
    const ids = {
      n_samples: 'sim-n', seed: 'sim-seed', 'setpoints.band': 'sim-band', 'mpc.prediction_horizon': 'mpc-ph',
      'mpc.control_horizon': 'mpc-ch', 'mpc.slack_weight': 'mpc-slack', 'noise.colour': 'sim-colour',
      'disturbance.signal.steps': 'sim-dist-at', 'disturbance.signal.sigma': 'sim-dist-size', 'disturbance.path': 'sim-dist-kind',
    };
    const input = ids[field] && document.getElementById(ids[field]);
    if (input) input.classList.add('invalid');
  }

  async function runSimulation() {
    const box = $('#sim-error');
    clearError(box);
    let request;
    try {
      request = simulationRequest();
    } catch (e) {
      showError(box, e, 'Check the simulation settings');
      return;
    }
    const button = $('#sim-run');
    button.disabled = true;
    const progress = $('#sim-progress');
    try {
      const accepted = await api('/simulations', { method: 'POST', json: request });
      refreshRunsSoon();
      const job = await trackJob('simulations', accepted.id, progress, $('#sim-status'), 'Simulation');
      const meta = await api(`/datasets/${encodeURIComponent(job.dataset_id)}`);
      setDataset(meta, job);
      setStatus($('#sim-status'), `Simulation ${job.id} finished: dataset ${meta.id}.`);
    } catch (e) {
      markSimField(e.field);
      showError(box, e, 'The simulation failed');
      setStatus($('#sim-status'), '');
    } finally {
      button.disabled = false;
      progress.hidden = true;
      refreshRunsSoon();
    }
  }

  /** Polls a job with a progress bar and status text; returns the finished job. */
  async function trackJob(kind, id, progress, status, label) {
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

  // ---------------------------------------------------------------- 2b. upload

  const STANDARD_COLUMN = /^(r|u|y|ym)\d+$|^(k|t)$/;

  async function chooseCsv(file) {
    clearError($('#csv-error'));
    S.csvFile = file || null;
    $('#csv-upload').disabled = !file;
    $('#csv-mapping').hidden = true;
    if (!file) {
      setStatus($('#csv-file-info'), '');
      return;
    }
    const head = await file.slice(0, 65536).text();
    const firstLine = head.split(/\r?\n/, 1)[0] ?? '';
    const columns = firstLine.split(',').map((c) => c.trim().replace(/^"(.*)"$/, '$1')).filter((c) => c !== '');
    S.csvColumns = columns;
    setStatus($('#csv-file-info'), `${file.name}, ${fmt(file.size / 1024, 3)} kB; columns: ${columns.join(', ') || '(none found)'}`);
    const standard = columns.length > 0 && columns.every((c) => STANDARD_COLUMN.test(c));
    if (!standard && columns.length) renderMapping(columns);
  }

  function renderMapping(columns) {
    const model = S.model;
    const { p, m } = dims(model);
    const select = (id, label, optional) => el('label', {}, label, el('select', { id, dataset: { optional: optional ? '1' : '' } },
      el('option', { value: '', text: optional ? '— none —' : '— choose —' }),
      columns.map((c) => el('option', { value: c, text: c }))));
    const fields = [
      Array.from({ length: p }, (_, i) => select(`map-r-${i + 1}`, `setpoint of ${outputName(model, i)}`)),
      Array.from({ length: m }, (_, j) => select(`map-u-${j + 1}`, `input ${inputName(model, j)}`)),
      Array.from({ length: p }, (_, i) => select(`map-y-${i + 1}`, `output ${outputName(model, i)}`)),
      Array.from({ length: p }, (_, i) => select(`map-ym-${i + 1}`, `model prediction of ${outputName(model, i)}`, true)),
      select('map-time', 'time or sample index', true),
    ];
    $('#csv-mapping-fields').replaceChildren(...fields.flat());
    // Preselect exact, case-insensitive name matches.
    const guess = (id, names) => {
      const found = columns.find((c) => names.some((n) => n.toLowerCase() === c.toLowerCase()));
      if (found) document.getElementById(id).value = found;
    };
    for (let i = 0; i < p; i++) {
      const out = outputName(model, i);
      guess(`map-r-${i + 1}`, [`r${i + 1}`, `sp${i + 1}`, `sp_${i + 1}`, `setpoint${i + 1}`, `${out}_sp`, `${out}sp`, `sp_${out}`, `${out}_setpoint`]);
      guess(`map-y-${i + 1}`, [`y${i + 1}`, out]);
      guess(`map-ym-${i + 1}`, [`ym${i + 1}`, `${out}_model`]);
    }
    for (let j = 0; j < m; j++) guess(`map-u-${j + 1}`, [`u${j + 1}`, inputName(model, j)]);
    guess('map-time', ['t', 'k', 'time']);
    $('#csv-mapping').hidden = false;
  }

  function collectMapping() {
    if ($('#csv-mapping').hidden) return null;
    const { p, m } = dims(S.model);
    const pick = (prefix, n, optional) => {
      const values = Array.from({ length: n }, (_, k) => document.getElementById(`map-${prefix}-${k + 1}`));
      if (optional && values.every((s) => !s.value)) return [];
      const missing = values.find((s) => !s.value);
      if (missing) {
        missing.classList.add('invalid');
        missing.focus();
        throw new ApiError(0, 'missing_column', `choose the column for “${missing.closest('label').firstChild.textContent}”`, missing.id);
      }
      return values.map((s) => s.value);
    };
    const mapping = { r: pick('r', p), u: pick('u', m), y: pick('y', p) };
    const ym = pick('ym', p, true);
    if (ym.length) mapping.ym = ym;
    const time = $('#map-time').value;
    if (time) mapping.time = time;
    return mapping;
  }

  async function uploadCsv() {
    const box = $('#csv-error');
    clearError(box);
    $$('#csv-mapping .invalid').forEach((n) => n.classList.remove('invalid'));
    if (!S.csvFile) return;
    const form = new FormData();
    form.append('file', S.csvFile, S.csvFile.name);
    try {
      const mapping = collectMapping();
      if (mapping) form.append('columns', JSON.stringify(mapping));
      const name = $('#csv-name').value.trim();
      if (name) form.append('name', name);
      $('#csv-upload').disabled = true;
      setStatus($('#csv-status'), 'Uploading…');
      const meta = await api('/datasets', { method: 'POST', body: form });
      setDataset(meta, null);
      setStatus($('#csv-status'), `Stored as ${meta.id}.`);
      refreshRunsSoon();
      await showPreparation(meta);
    } catch (e) {
      setStatus($('#csv-status'), '');
      showError(box, e, `The file ${S.csvFile.name} was not accepted`);
    } finally {
      $('#csv-upload').disabled = !S.csvFile;
    }
  }

  // What the analysis will make of uploaded data, before it runs: sample time, units and
  // operating point, gaps, and the data themselves (missing samples show as breaks).
  async function showPreparation(meta) {
    const box = $('#csv-preparation');
    box.hidden = true;
    if (!S.modelRef || !S.model) return;
    const id = encodeURIComponent(meta.id);
    let prep, series;
    try {
      [prep, series] = await Promise.all([
        api(`/datasets/${id}/preparation`, { method: 'POST', json: { model: S.modelRef } }),
        api(`/datasets/${id}/json`),
      ]);
    } catch (e) {
      showError($('#csv-error'), e, 'The analysis could not read these data against the model above');
      return;
    }
    const unit = prep.channels.time_unit || 'time units';
    const st = prep.sample_time;
    const point = prep.operating_point;
    const gaps = prep.gaps;
    const channelList = (list, values) => list.map((c, k) => `${c.name} ${fmt(values[k], 5)}${c.unit ? ` ${c.unit}` : ''}`).join(', ');
    const facts = [
      `Sample time: ${fmt(st.data, 5)} ${unit} (${st.time_column === 'index' ? 'a sample index: the model\'s' : `from the ${st.time_column} column`})${st.model_resampled ? `; the model (ts ${fmt(st.model, 5)}) will be discretised at it` : ''}.`,
      point.inputs
        ? `Operating point (${point.source}): inputs ${channelList(prep.channels.inputs, point.inputs)}; outputs ${channelList(prep.channels.outputs, point.outputs)}.`
        : 'Read as deviation variables: no operating point subtracted.',
      `Why: ${point.reason}.`,
      `Missing samples: ${gaps.n_excluded} of ${gaps.n_samples} (${fmt(100 * gaps.share, 3)} %)${gaps.runs.length ? ` in ${gaps.runs.length} runs, filled with the last good value and excluded` : ''}.`,
      ...point.notes,
    ];
    $('#prep-facts').replaceChildren(...facts.map((text) => el('li', { text })));
    box.hidden = false;
    const plots = $('#prep-plots');
    S.prepPlots.forEach((plot) => plot.destroy());
    S.prepPlots = [];
    plots.replaceChildren();
    if (typeof uPlot !== 'function') return;
    const u = unitsFor(S.model);
    const charts = series.y.map((y, i) => ({
      title: `${outputName(S.model, i)} as recorded`, unit: u.output(i),
      lines: [
        { label: `setpoint r${i + 1}`, data: series.r[i], stroke: '#555d66', dash: [6, 4], stepped: true },
        { label: `measured ${outputName(S.model, i)}`, data: y, stroke: COLOURS[0] },
      ],
    }));
    charts.push({
      title: 'Inputs as recorded', unit: u.input(0),
      lines: series.u.map((data, j) => ({ label: inputName(S.model, j), data, stroke: COLOURS[(j + 2) % COLOURS.length], stepped: true })),
    });
    const width = Math.max(280, plots.clientWidth - 4);
    for (const chart of charts) {
      const plotBox = el('div', { class: 'series-plot plot', dataset: { plot: 'preparation' } }, el('h4', { text: chart.title }));
      plots.append(plotBox);
      S.prepPlots.push(new uPlot(seriesOptions(chart, width, `time (${st.time_column === 'timestamp' ? 's since 1970' : unit})`, null), [series.time, ...chart.lines.map((l) => l.data)], plotBox));
    }
  }

  function setupDropZone() {
    const zone = $('#drop-zone');
    zone.addEventListener('dragover', (e) => {
      e.preventDefault();
      zone.classList.add('over');
    });
    zone.addEventListener('dragleave', () => zone.classList.remove('over'));
    zone.addEventListener('drop', (e) => {
      e.preventDefault();
      zone.classList.remove('over');
      const file = e.dataTransfer?.files?.[0];
      if (file) chooseCsv(file).catch((err) => showError($('#csv-error'), err, 'Could not read the file'));
    });
    $('#csv-file').addEventListener('change', (e) => {
      chooseCsv(e.target.files[0]).catch((err) => showError($('#csv-error'), err, 'Could not read the file'));
    });
  }

  // ---------------------------------------------------------------- 2c. stored datasets

  async function loadDatasets() {
    const list = await api('/datasets?limit=200');
    const select = $('#dataset-select');
    select.replaceChildren(...list.items.map((d) => el('option', {
      value: d.id,
      text: `${d.name ? `${d.name} · ` : ''}${d.id} · ${d.n_samples} samples · ${d.n_outputs}×${d.n_inputs} · ${d.source} · ${fmtTime(d.created_at)}`,
    })));
    if (!list.items.length) select.append(el('option', { value: '', text: 'no datasets stored yet' }));
    return list.items;
  }

  async function useStoredDataset() {
    const id = $('#dataset-select').value;
    clearError($('#dataset-error'));
    if (!id) return;
    try {
      const meta = await api(`/datasets/${encodeURIComponent(id)}`);
      const sim = meta.simulation_id ? await api(`/simulations/${encodeURIComponent(meta.simulation_id)}`) : null;
      setDataset(meta, sim);
    } catch (e) {
      showError($('#dataset-error'), e, 'Could not open the dataset');
    }
  }

  function describeMismatches(request) {
    const list = request?.mismatches || [];
    if (!list.length) return 'no mismatch injected';
    return list.map((mm) => [
      mm.submodel,
      mm.gain !== undefined && mm.gain !== 1 ? `gain ×${fmt(mm.gain)}` : null,
      mm.tau !== undefined && mm.tau !== 1 ? `τ ×${fmt(mm.tau)}` : null,
      mm.delay ? `dead time +${fmt(mm.delay)}` : null,
    ].filter(Boolean).join(' ')).join('; ');
  }

  function setDataset(meta, sim) {
    S.dataset = meta;
    S.datasetSim = sim;
    updateDataCurrent();
  }

  function updateDataCurrent() {
    const node = $('#data-current');
    const meta = S.dataset;
    $('#an-run').disabled = !meta;
    if (!meta) {
      node.textContent = 'No data yet: simulate, upload or pick a stored dataset.';
      delete node.dataset.datasetId;
      return;
    }
    node.dataset.datasetId = meta.id;
    const origin = meta.source === 'simulation' && S.datasetSim
      ? `simulated by ${S.datasetSim.id}, ${describeMismatches(S.datasetSim.request)}` : meta.source;
    let text = `Data to analyse: ${meta.name ? `${meta.name} · ` : ''}${meta.id} — ${meta.n_samples} samples, ${meta.n_inputs} inputs, ${meta.n_outputs} outputs${meta.has_model_predictions ? ', with model predictions' : ''} (${origin}).`;
    if (S.model) {
      const { p, m } = dims(S.model);
      if (p !== meta.n_outputs || m !== meta.n_inputs) text += ` Note: the model above is ${p}×${m}, the data ${meta.n_outputs}×${meta.n_inputs}.`;
    }
    node.textContent = text;
  }

  // ---------------------------------------------------------------- 3. analysis options

  const OPTION_LABELS = {
    family_alpha: 'False-alarm probability, all submodels together',
    identification_fraction: 'Share of samples that estimate (the rest judge)',
    method: 'Method',
    methods: 'Methods',
    structure: 'Decorrelation model',
    structures: 'Decorrelation models',
    paper: "The paper's method",
    max_lag: 'Largest lag of the correlation',
    arx_orders: 'ARX orders tried',
    fir_orders: 'FIR orders tried',
    limits: 'Limits',
    limit: 'Limit',
  };

  const ENUM_LABELS = {
    structured: 'structured re-identification',
    paper_arx: "the paper's partial correlation, ARX",
    paper_fir: "the paper's partial correlation, FIR",
  };

  const humanise = (key) => OPTION_LABELS[key] || key.replace(/_/g, ' ').replace(/^./, (c) => c.toUpperCase());

  function resolveSchema(schema) {
    let s = schema || {};
    for (let guard = 0; s.$ref && guard < 20; guard++) {
      const name = s.$ref.replace('#/components/schemas/', '');
      s = { ...(S.schema?.components?.schemas?.[name] || {}), description: s.description ?? S.schema?.components?.schemas?.[name]?.description };
    }
    // Option<T> is `oneOf [null, T]` or `type: [T, "null"]`: drop the null.
    const alternatives = s.oneOf || s.anyOf;
    if (alternatives) {
      const real = alternatives.filter((a) => a.type !== 'null');
      if (real.length === 1) return { ...resolveSchema(real[0]), description: s.description ?? real[0].description };
      const consts = real.map(resolveSchema);
      if (consts.every((c) => c.enum || c.const !== undefined)) {
        return { type: 'string', enum: consts.flatMap((c) => c.enum || [c.const]), description: s.description };
      }
    }
    if (Array.isArray(s.type)) {
      const real = s.type.filter((t) => t !== 'null');
      s = { ...s, type: real.length === 1 ? real[0] : real };
    }
    return s;
  }

  // "(default 0.5, the paper's halves)" → "0.5".
  const defaultIn = (description) => /\(default:? ([^),;]*)/i.exec(description || '')?.[1]?.replace(/`/g, '').trim();

  function renderAnalysisOptions() {
    const container = $('#analysis-options');
    const root = resolveSchema({ $ref: '#/components/schemas/AnalysisRequest' });
    // The choice of method first; the rest in the schema's order.
    const props = Object.entries(root.properties || {}).filter(([key]) => key !== 'dataset_id' && key !== 'model')
      .sort(([a], [b]) => (b === 'method') - (a === 'method'));
    container.replaceChildren(...props.map(([key, schema]) => optionField(key, schema, key)));
    if (!props.length) container.append(el('p', { class: 'hint', text: 'This service offers no options beyond the data and the model.' }));
  }

  function optionField(key, rawSchema, path) {
    const schema = resolveSchema(rawSchema);
    const description = schema.description || rawSchema.description || '';
    const fallback = defaultIn(description);
    const desc = description ? el('p', { class: 'desc', text: description.replace(/\s+/g, ' ').replace(/`/g, '') }) : null;
    const label = humanise(key);
    const common = { dataset: { option: path, kind: '' } };
    if (schema.type === 'object' && schema.properties) {
      return el('fieldset', { dataset: { optionGroup: path } }, el('legend', { text: label }), desc,
        Object.entries(schema.properties).map(([k, s]) => optionField(k, s, `${path}.${k}`)));
    }
    if (schema.enum) {
      common.dataset.kind = 'enum';
      return el('label', {}, label, el('select', common,
        el('option', { value: '', text: fallback ? `default (${fallback})` : 'default' }),
        schema.enum.map((v) => el('option', { value: v, text: ENUM_LABELS[v] || v }))), desc);
    }
    if (schema.type === 'boolean') {
      common.dataset.kind = 'boolean';
      return el('label', {}, label, el('select', common, el('option', { value: '', text: 'default' }),
        el('option', { value: 'true', text: 'yes' }), el('option', { value: 'false', text: 'no' })), desc);
    }
    if (schema.type === 'integer' || schema.type === 'number') {
      common.dataset.kind = schema.type;
      return el('label', {}, label, el('input', {
        ...common, type: 'number', step: schema.type === 'integer' ? '1' : 'any', class: 'num-m', placeholder: fallback ?? 'default',
        min: schema.minimum, max: schema.maximum,
      }), desc);
    }
    if (schema.type === 'array') {
      const items = resolveSchema(schema.items || {});
      if (schema.minItems === 2 && schema.maxItems === 2 && (items.type === 'integer' || items.type === 'number')) {
        const step = items.type === 'integer' ? '1' : 'any';
        return el('label', {}, label, el('span', { class: 'pair', dataset: { option: path, kind: 'pair' } },
          el('input', { type: 'number', step, placeholder: 'from', 'aria-label': `${label} from` }), '…',
          el('input', { type: 'number', step, placeholder: 'to', 'aria-label': `${label} to` })), desc);
      }
      if (items.enum) {
        common.dataset.kind = 'enum-list';
        return el('label', {}, label, el('select', { ...common, multiple: true, size: Math.min(items.enum.length, 4) },
          items.enum.map((v) => el('option', { value: v, text: v }))), desc);
      }
      common.dataset.kind = items.type === 'string' ? 'string-list' : 'number-list';
      return el('label', {}, `${label} (comma-separated)`, el('input', { ...common, type: 'text', placeholder: fallback ?? 'default' }), desc);
    }
    common.dataset.kind = 'string';
    return el('label', {}, label, el('input', { ...common, type: 'text', placeholder: fallback ?? 'default' }), desc);
  }

  function setPath(target, path, value) {
    const keys = path.split('.');
    let node = target;
    for (const k of keys.slice(0, -1)) node = node[k] ??= {};
    node[keys.at(-1)] = value;
  }

  function collectAnalysisOptions() {
    const options = {};
    $$('#analysis-options .invalid').forEach((n) => n.classList.remove('invalid'));
    for (const node of $$('#analysis-options [data-option]')) {
      const { option, kind } = node.dataset;
      let value;
      if (kind === 'pair') {
        const [a, b] = $$('input', node).map((i) => i.valueAsNumber);
        if (Number.isNaN(a) && Number.isNaN(b)) continue;
        if (Number.isNaN(a) || Number.isNaN(b)) throw fieldProblem($$('input', node)[Number.isNaN(a) ? 0 : 1], `${option}: give both ends of the range`);
        value = [a, b];
      } else if (kind === 'enum-list') {
        value = Array.from(node.selectedOptions).map((o) => o.value);
        if (!value.length) continue;
      } else if (node.value === '') {
        continue;
      } else if (kind === 'number' || kind === 'integer') {
        value = node.valueAsNumber;
        if (Number.isNaN(value)) throw fieldProblem(node, `${option} is not a number`);
      } else if (kind === 'boolean') {
        value = node.value === 'true';
      } else if (kind === 'number-list') {
        value = node.value.split(',').map((s) => Number(s.trim()));
        if (value.some(Number.isNaN)) throw fieldProblem(node, `${option}: a comma-separated list of numbers`);
      } else if (kind === 'string-list') {
        value = node.value.split(',').map((s) => s.trim()).filter(Boolean);
      } else {
        value = node.value;
      }
      setPath(options, option, value);
    }
    return options;
  }

  async function runAnalysis() {
    const box = $('#an-error');
    clearError(box);
    if (!S.dataset) return;
    let request;
    try {
      request = { dataset_id: S.dataset.id, model: S.modelRef, ...collectAnalysisOptions() };
    } catch (e) {
      showError(box, e, 'Check the analysis options');
      return;
    }
    $('#an-run').disabled = true;
    try {
      await submitAnalysis(request, $('#an-progress'), $('#an-status'));
    } catch (e) {
      const input = e.field && $(`#analysis-options [data-option="${CSS.escape(e.field)}"]`);
      if (input) input.classList.add('invalid');
      showError(box, e, 'The analysis failed');
      setStatus($('#an-status'), '');
    } finally {
      $('#an-run').disabled = !S.dataset;
    }
  }

  async function submitAnalysis(request, progress, status) {
    const accepted = await api('/analyses', { method: 'POST', json: request });
    // A reload or a bookmark while it runs comes back to this job.
    history.replaceState(null, '', `#analysis=${accepted.id}`);
    refreshRunsSoon();
    const job = await trackJob('analyses', accepted.id, progress, status, 'Analysis');
    setStatus(status, `Analysis ${job.id} finished.`);
    refreshRunsSoon();
    await showAnalysis(job);
    return job;
  }

  // ---------------------------------------------------------------- 4. results

  async function openAnalysis(id) {
    const status = $('#an-status');
    clearError($('#an-error'));
    try {
      let job = await api(`/analyses/${encodeURIComponent(id)}`);
      if (!DONE_STATES.has(job.status)) job = await trackJob('analyses', id, $('#an-progress'), status, 'Analysis');
      if (job.status === 'failed') {
        const e = job.error || {};
        throw new ApiError(0, e.code || 'job_failed', e.message || 'the analysis failed', e.field);
      }
      setStatus(status, `Showing analysis ${job.id}.`);
      await showAnalysis(job);
    } catch (e) {
      showError($('#an-error'), e, `Analysis ${id}`);
    }
  }

  async function showAnalysis(job) {
    const section = $('#results');
    section.dataset.state = 'loading';
    const report = job.report;
    if (!report) throw new ApiError(0, 'no_report', `analysis ${job.id} has no report`, null);
    const datasetId = job.dataset_id || job.request?.dataset_id;
    const [meta, series, model] = await Promise.all([
      api(`/datasets/${encodeURIComponent(datasetId)}`),
      api(`/datasets/${encodeURIComponent(datasetId)}/json`),
      resolveModel(job.request?.model ?? S.modelRef),
    ]);
    const sim = meta.simulation_id ? await api(`/simulations/${encodeURIComponent(meta.simulation_id)}`).catch((e) => {
      if (e.status === 404) return null; // the simulation was deleted; its dataset stays
      throw e;
    }) : null;
    S.result = { job, report, meta, series, model, sim };
    history.replaceState(null, '', `#analysis=${job.id}`);
    section.hidden = false;
    section.dataset.analysisId = job.id;
    renderResults();
    section.dataset.state = 'ready';
    section.scrollIntoView({ block: 'start' });
  }

  /** Runs `render` into `container`; a failure is shown there and marked for everyone to see. */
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
    const { job, report, meta, model } = S.result;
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
    if (!S.rerunning) setStatus($('#rerun-status'), '');

    const flagged = report.flagged || [];
    const verdict = $('#res-verdict');
    verdict.className = `verdict ${flagged.length ? 'bad' : 'ok'}`;
    verdict.textContent = flagged.length
      ? `⚠ ${flagged.length === 1 ? 'One submodel contradicts' : `${flagged.length} submodels contradict`} the data: ${flagged.join(', ')}. ${report.consistency?.message && !report.consistency.consistent ? '' : ''}`
      : `✓ ${report.consistency?.message || 'No submodel contradicts the data.'}`;
    if (method.description) verdict.append(el('span', { class: 'method-desc', text: `Method: ${method.description}.` }));

    const prep = report.preparation;
    const offsets = (prep?.output_offsets || []).map((o) => `Offset of ${o.output}: ${fmt(o.offset, 4)}${o.unit ? ` ${o.unit}` : ''} (residual σ ${fmt(o.residual_std, 3)}): a bias of the operating point, not a submodel mismatch.`);
    $('#res-preparation').replaceChildren(...[...(prep?.summary || []), ...offsets].map((text) => el('li', { text })));
    guarded($('#res-grid'), 'the submodel matrix', () => renderGrid(model, report, u));
    guarded($('#res-improvement'), 'the improvement', () => renderImprovement(model, report, u));
    guarded($('#res-findings'), 'the findings', () => renderFindings(model, report, u));
    guarded($('#res-tests'), "every submodel's test", () => renderTests(report));
    guarded($('#res-extended'), 'the extended model', () => renderExtended(model, report));
    guarded($('#res-paper'), "the paper's method", () => renderPaper(model, report));
    guarded($('#res-series'), 'the time series', () => renderSeries(model, S.result.series, u));
  }

  function submodelTests(report) {
    return report.submodels || report.tests || [];
  }

  const factor = (p, key) => p?.[`${key}_factor`] ?? p?.[key];
  const addedDelay = (p) => p?.added_delay ?? p?.delay;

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

  function injectedFor(sim, name) {
    return (sim?.request?.mismatches || []).find((mm) => mm.submodel === name) || null;
  }

  function renderGrid(model, report, u) {
    const { p, m } = dims(model);
    const flagged = new Set(report.flagged || []);
    const tests = new Map(submodelTests(report).map((t) => [t.submodel, t]));
    const findings = new Map((report.findings || []).map((f) => [f.submodel, f]));
    const paper = paperBlocks(report.paper);
    const table = $('#res-grid');
    const head = el('tr', {}, el('th', { scope: 'col', text: 'output ← input' }),
      Array.from({ length: m }, (_, j) => el('th', { scope: 'col', text: inputName(model, j) })));
    const rows = Array.from({ length: p }, (_, i) => el('tr', {}, el('th', { scope: 'row', text: outputName(model, i) }),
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
          return el('span', { class: 'small', text: `paper, ${block.label}: max|r| ${fmt(s.maxAbs, 3)} ${s.flagged ? '> ' : '≤ '}${fmt(s.limitHigh, 3)}${s.flagged ? ' ⚠' : ''}` });
        });
        const inj = injectedFor(S.result.sim, name);
        return el('td', {
          class: state, dataset: { submodel: name, flagged: String(isFlagged), injected: String(Boolean(inj)) },
        },
        el('span', { class: 'name', text: name }), ' ', el('span', { class: 'small', text: `${outputName(model, i)} ← ${inputName(model, j)}` }),
        el('span', { class: 'verdict-word', text: word }), causes, stats, paperLines,
        inj ? el('span', { class: 'inj', text: `◆ injected: ${describeMismatches({ mismatches: [inj] }).replace(`${name} `, '')}` }) : null);
      })));
    const alpha = fmt(report.method?.per_test_alpha ?? report.per_test_alpha, 2);
    const method = report.method?.name || 'structured';
    const caption = method === 'structured' ? `Each submodel tested at the ${alpha} level`
      : `Verdicts of ${ENUM_LABELS[method] || method}; the structured method's F tests (each at the ${alpha} level) for comparison`;
    table.replaceChildren(el('caption', { text: caption }),
      el('thead', {}, head), el('tbody', {}, rows));
  }

  function estimateCell(modelValue, estimate, se, unit) {
    if (!isNum(estimate)) return el('td', { text: '—' });
    const uncertainty = isNum(se) ? ` ± ${fmt(se, 2)}` : '';
    return el('td', {}, `${fmt(modelValue)} → `, el('strong', { text: `${fmt(estimate)}${uncertainty}` }), unit ? ` ${unit}` : '');
  }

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
    container.replaceChildren(view,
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

  function adoptModel(model) {
    $$('input[name="model-source"]').forEach((r) => { r.checked = r.value === 'custom'; });
    $('#custom-model').hidden = false;
    $('#preset-wrap').hidden = true;
    S.model = clone(model);
    startCustom();
    $('#step-model').scrollIntoView({ block: 'start' });
  }

  // -- improvement bars

  function renderImprovement(model, report, u) {
    const container = $('#res-improvement');
    const outputs = report.improvement?.outputs || [];
    if (!outputs.length) {
      container.replaceChildren(el('p', { class: 'hint', text: 'The report has no improvement figures.' }));
      return;
    }
    const W = 520, rowH = 62, left = 96, right = 150, top = 22;
    const H = top + outputs.length * rowH + 26;
    const plotW = W - left - right;
    const svg = svgEl('svg', { viewBox: `0 0 ${W} ${H}`, role: 'img', 'aria-labelledby': 'improvement-title' });
    svg.append(svgEl('title', { id: 'improvement-title' }, 'Held-out residual variance before and after the extension, per output, relative to before'));
    svg.append(svgEl('text', { x: left, y: 14, 'font-size': 11, fill: '#555d66' }, 'residual variance on held-out samples, % of before'));
    for (const [k, o] of outputs.entries()) {
      const i = (o.output ?? k + 1) - 1;
      const y0 = top + k * rowH;
      const before = o.residual_variance_before, after = o.residual_variance_after;
      const ratio = isNum(before) && before > 0 && isNum(after) ? after / before : null;
      svg.append(svgEl('text', { x: left - 8, y: y0 + 26, 'text-anchor': 'end', 'font-size': 12, 'font-weight': 600 }, outputName(model, i)));
      // Widths relative to "before" (two thirds of the plot, so that a worse "after" fits).
      const bar = (y, frac, colour, label, text, faded) => {
        const w = Math.max(1.5, plotW * (2 / 3) * Math.min(frac ?? 0, 1.5));
        svg.append(svgEl('rect', { x: left, y, width: w, height: 18, fill: colour, stroke: '#1b1f24', 'stroke-width': 0.6, 'fill-opacity': faded ? 0.55 : 1 }));
        svg.append(svgEl('text', { x: Math.min(left + w + 5, W - right + 4), y: y + 13, 'font-size': 11 }, `${label}: ${text}`));
      };
      const varUnit = u.output(i) ? ` (${u.output(i)})²` : '';
      const change = !isNum(o.reduction_pct) ? ''
        : Math.abs(o.reduction_pct) < 0.005 ? ', unchanged'
          : o.reduction_pct > 0 ? `, ${fmtPct(o.reduction_pct)} less` : `, ${fmtPct(-o.reduction_pct)} more`;
      bar(y0 + 4, 1, '#8a949e', 'before', `${fmt(before, 3)}${varUnit}`, true);
      bar(y0 + 26, ratio, '#0072B2', 'after', `${fmt(after, 3)}${varUnit}${change}`);
      if (isNum(o.ppe_before)) {
        svg.append(svgEl('text', { x: left, y: y0 + 58, 'font-size': 10.5, fill: '#555d66' }, `PPE ${fmt(o.ppe_before, 3)} % → ${fmt(o.ppe_after, 3)} %`));
      }
    }
    // The "before" bar spans two thirds of the width: "after" may be worse and needs room.
    const x100 = left + plotW * (2 / 3);
    svg.append(svgEl('line', { x1: x100, x2: x100, y1: top - 4, y2: H - 16, stroke: '#555d66', 'stroke-dasharray': '3 3' }));
    svg.append(svgEl('text', { x: x100, y: H - 4, 'text-anchor': 'middle', 'font-size': 10.5, fill: '#555d66' }, '100 % (before)'));
    const held = report.improvement?.held_out;
    container.replaceChildren(el('div', { class: 'plot', dataset: { plot: 'improvement' } }, svg),
      held ? el('p', { class: 'hint', text: `Held-out samples ${held[0]}–${held[1] - 1}; the reduction is 100 · (before − after) / before.` }) : null);
  }

  // -- the paper's method (partial correlation with ARX/FIR decorrelation)

  /** The report's `paper` part as a list of blocks, one per decorrelation structure, whatever
   * the nesting: `{arx, fir}`, a list, or one result. */
  function paperBlocks(paper) {
    if (!paper) return [];
    let raw;
    if (Array.isArray(paper)) raw = paper.map((d) => [structureLabel(d), d]);
    else if (paper.arx || paper.fir || paper.ARX || paper.FIR) {
      raw = Object.entries(paper).filter(([, d]) => d && typeof d === 'object' && !Array.isArray(d)).map(([k, d]) => [k.toUpperCase(), d]);
    } else if (Array.isArray(paper.results)) raw = paper.results.map((d) => [structureLabel(d), d]);
    else raw = [[structureLabel(paper), paper]];
    // `{structure, result, error}`: a run that could not be made carries its reason instead.
    return raw.map(([label, data]) => {
      if ('result' in data || 'error' in data) {
        if (!data.result) return { label, error: data.error || 'no result and no reason given', submodels: [], models: [], flagged: [] };
        return normalisePaper(label, data.result);
      }
      return normalisePaper(label, data);
    });
  }

  function structureLabel(d) {
    const s = d.structure ?? d.settings?.structure ?? d.decorrelation ?? d.method;
    return s ? String(s).toUpperCase() : 'paper';
  }

  function normalisePaper(label, d) {
    const list = (d.submodels || d.correlations || d.cross_correlations || []).flat();
    const submodels = list.map((s) => {
      const c = s.correlation || s.crosscorr || s.ccf || s;
      const limit = s.limit ?? c.limit;
      const [lo, hi] = Array.isArray(s.limits) ? s.limits
        : [s.lower_limit ?? s.lower ?? (isNum(limit) ? -limit : null), s.upper_limit ?? s.upper ?? limit];
      const values = (c.values || c.r || c.corr || []).map((v) => (isNum(v) ? v : null));
      const lags = c.lags || values.map((_, k) => k - Math.floor(values.length / 2));
      const name = s.submodel || s.name || (isNum(s.output) && isNum(s.input) ? subName(s.output - 1, s.input - 1) : '?');
      const maxAbs = s.max_abs ?? s.max_abs_corr ?? (values.length ? Math.max(...values.filter(isNum).map(Math.abs)) : null);
      return { name, lags, values, limitLow: lo, limitHigh: hi, maxAbs, lagOfMax: s.lag_of_max, flagged: Boolean(s.flagged), status: s.status };
    });
    const models = (d.models || d.decorrelation_models || []).map((mdl) => {
      const sweep = mdl.sweep || mdl;
      const rows = sweep.rows || sweep.table || mdl.ppe || [];
      let chosen = sweep.chosen ?? mdl.chosen;
      if (!isNum(chosen)) chosen = rows.findIndex((r) => r.chosen);
      const params = mdl.parameters || mdl.chosen_model || sweep.chosen_model || (mdl.a || mdl.b ? { a: mdl.a, b: mdl.b } : null);
      return { name: mdl.name || mdl.target || '?', target: mdl.target, regressors: mdl.regressors || [], nk: mdl.nk, rows, chosen, params, role: mdl.role };
    });
    return { label, submodels, models, flagged: d.flagged || submodels.filter((s) => s.flagged).map((s) => s.name), raw: d };
  }

  function renderPaper(model, report) {
    const container = $('#res-paper');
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
    const injected = (name) => injectedFor(S.result.sim, name);
    const comparison = el('div', { class: 'scroll-x' }, el('table', { class: 'data', dataset: { table: 'methods' } },
      el('caption', { text: 'The methods side by side: which submodels each flags' }),
      el('thead', {}, el('tr', {}, el('th', { text: 'Submodel' }), el('th', { text: `structured${used('structured')}` }),
        blocks.map((b) => el('th', { text: `paper, ${b.label}${used(methodKey(b.label))}` })), S.result.sim ? el('th', { text: 'injected' }) : null)),
      el('tbody', {}, names.map((name) => el('tr', {},
        el('th', { scope: 'row', text: name }),
        el('td', { class: 'text', text: structured.has(name) ? verdict(structured.get(name)) : '—' }),
        blocks.map((b) => {
          if (b.error) return el('td', { class: 'text', text: 'could not run' });
          const s = b.submodels.find((x) => x.name === name);
          return el('td', { class: 'text', text: s ? `${verdict(s.flagged)} (max|r| ${fmt(s.maxAbs, 3)})` : '—' });
        }),
        S.result.sim ? el('td', { class: 'text', text: injected(name) ? `◆ ${describeMismatches({ mismatches: [injected(name)] })}` : '' }) : null)))));
    container.replaceChildren(el('h3', { text: "The paper's partial-correlation method" }), comparison, ...blocks.map((block, index) => {
      const section = el('section', { class: 'paper-block', dataset: { paper: block.label } });
      section.append(el('h3', { text: `The paper's partial-correlation method, ${block.label} decorrelation` }));
      if (block.error) {
        // Not a fault of the page: the method itself could not run on these data. Say why.
        section.append(el('p', { class: 'note', role: 'note', text: `⚠ The ${block.label} variant could not run on these data: ${block.error}` }));
        return section;
      }
      section.append(el('p', { class: 'hint', text: `Flagged by this method: ${block.flagged.length ? block.flagged.join(', ') : 'none'}. A submodel is flagged when its cross-correlation leaves the limits at any lag.` }));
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

  function stemPlot(model, s) {
    const W = 340, H = 190, L = 42, R = 8, T = 10, B = 30;
    const values = s.values || [];
    const lags = s.lags || [];
    const hi = isNum(s.limitHigh) ? s.limitHigh : null;
    const lo = isNum(s.limitLow) ? s.limitLow : (hi !== null ? -hi : null);
    const span = Math.max(...values.filter(isNum).map(Math.abs), Math.abs(hi ?? 0), Math.abs(lo ?? 0), 1e-9) * 1.12;
    const lagMin = Math.min(...lags, 0), lagMax = Math.max(...lags, 1);
    const x = (lag) => L + (W - L - R) * (lag - lagMin) / Math.max(lagMax - lagMin, 1);
    const y = (v) => T + (H - T - B) * (1 - (v + span) / (2 * span));
    const svg = svgEl('svg', { viewBox: `0 0 ${W} ${H}`, role: 'img', 'aria-label': `${s.name}: cross-correlation over lags ${lagMin} to ${lagMax}, largest |r| ${fmt(s.maxAbs, 3)}, limits ${fmt(lo, 3)} and ${fmt(hi, 3)}; ${s.flagged ? 'outside the limits' : 'within the limits'}` });
    // Axes and ticks.
    svg.append(svgEl('line', { x1: L, x2: W - R, y1: y(0), y2: y(0), stroke: '#1b1f24', 'stroke-width': 0.8 }));
    svg.append(svgEl('line', { x1: L, x2: L, y1: T, y2: H - B, stroke: '#1b1f24', 'stroke-width': 0.8 }));
    for (const v of [-span / 1.12, 0, span / 1.12]) {
      svg.append(svgEl('text', { x: L - 4, y: y(v) + 3.5, 'text-anchor': 'end', 'font-size': 9.5 }, fmt(v, 2)));
    }
    const tickStep = Math.max(1, Math.ceil((lagMax - lagMin) / 8 / 5) * 5);
    for (let lag = Math.ceil(lagMin / tickStep) * tickStep; lag <= lagMax; lag += tickStep) {
      svg.append(svgEl('line', { x1: x(lag), x2: x(lag), y1: H - B, y2: H - B + 3, stroke: '#1b1f24' }));
      svg.append(svgEl('text', { x: x(lag), y: H - B + 13, 'text-anchor': 'middle', 'font-size': 9.5 }, String(lag)));
    }
    svg.append(svgEl('text', { x: (L + W - R) / 2, y: H - 3, 'text-anchor': 'middle', 'font-size': 10, fill: '#555d66' }, 'lag (samples)'));
    // Limits: dashed, as in the paper's figures.
    for (const [v, name] of [[hi, 'upper'], [lo, 'lower']]) {
      if (v === null) continue;
      svg.append(svgEl('line', { x1: L, x2: W - R, y1: y(v), y2: y(v), stroke: '#a4161a', 'stroke-width': 1.2, 'stroke-dasharray': '5 3', dataset: { limit: name } }));
    }
    // Stems: a filled square where the value leaves the limits, an open circle inside.
    values.forEach((v, k) => {
      if (!isNum(v)) return; // undefined at this lag (JSON null)
      const outside = (hi !== null && v > hi) || (lo !== null && v < lo);
      const cx = x(lags[k]);
      svg.append(svgEl('line', { x1: cx, x2: cx, y1: y(0), y2: y(v), stroke: outside ? '#a4161a' : '#0072B2', 'stroke-width': 1.3 }));
      svg.append(outside
        ? svgEl('rect', { x: cx - 3, y: y(v) - 3, width: 6, height: 6, fill: '#a4161a' })
        : svgEl('circle', { cx, cy: y(v), r: 2.6, fill: '#fff', stroke: '#0072B2', 'stroke-width': 1.2 }));
    });
    const ij = parseSubName(s.name);
    const caption = ij ? `${s.name}: ${outputName(model, ij[0])} ← ${inputName(model, ij[1])}` : s.name;
    return el('figure', { class: `plot${s.flagged ? ' flagged' : ''}`, dataset: { plot: 'stem', submodel: s.name } },
      el('h4', { text: `${caption} ${s.flagged ? '⚠ outside the limits' : '✓ within'}` }), svg);
  }

  /** The paper's order: n for ARX [n n nk], m for FIR; the full [na nb nk] otherwise. */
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

  /** The chosen model's polynomials, each coefficient under the power of q⁻¹ it multiplies
   * (B's first coefficient sits at the input delay nk). */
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

  // -- time series (uPlot)

  function destroyPlots() {
    for (const plot of S.plots) plot.destroy();
    S.plots = [];
  }

  function renderSeries(model, series, u) {
    const container = $('#res-series');
    destroyPlots();
    container.replaceChildren();
    if (typeof uPlot !== 'function') throw new Error('the plotting library (static/vendor/uplot) did not load');
    const t = series.time;
    const p = series.y.length, m = series.u.length;
    const ym = series.ym;
    const charts = [];
    for (let i = 0; i < p; i++) {
      const lines = [
        { label: `setpoint r${i + 1}`, data: series.r[i], stroke: '#555d66', dash: [6, 4], stepped: true },
        { label: `measured ${outputName(model, i)}`, data: series.y[i], stroke: COLOURS[0] },
      ];
      if (ym) lines.push({ label: `model prediction ym${i + 1}`, data: ym[i], stroke: COLOURS[1], dash: [2, 2] });
      charts.push({ title: `Output ${outputName(model, i)}: setpoint, measurement and model prediction`, unit: u.output(i), lines });
    }
    charts.push({
      title: 'Inputs (controller moves)', unit: m === 1 || new Set(Array.from({ length: m }, (_, j) => u.input(j))).size === 1 ? u.input(0) : '',
      lines: series.u.map((data, j) => ({ label: inputName(model, j), data, stroke: COLOURS[(j + 2) % COLOURS.length], stepped: true })),
    });
    if (ym) {
      charts.push({
        title: 'Residuals y − ym (what the model does not explain)', unit: p === 1 || new Set(Array.from({ length: p }, (_, i) => u.output(i))).size === 1 ? u.output(0) : '',
        lines: series.y.map((y, i) => ({ label: `e${i + 1} (${outputName(model, i)})`, data: y.map((v, k) => v - ym[i][k]), stroke: COLOURS[(i + 4) % COLOURS.length] })),
      });
    } else {
      container.append(el('p', { class: 'hint', text: 'These data carry no model predictions: the analysis computed them from the model and the inputs; residual plots need them stored with the data.' }));
    }
    const width = Math.max(280, container.clientWidth - 4);
    for (const chart of charts) {
      const box = el('div', { class: 'series-plot plot', dataset: { plot: 'series' } }, el('h4', { text: chart.title }));
      container.append(box);
      const options = seriesOptions(chart, width, model.ts === 1 ? `time (${u.time})` : 'time or sample index', 'mpmscope-series');
      options.hooks = { setScale: [(plot, key) => { if (key === 'x') syncZoom(plot); }] };
      S.plots.push(new uPlot(options, [t, ...chart.lines.map((l) => l.data)], box));
    }
  }

  // uPlot options for one chart of time series; `syncKey` links the cursors of a group.
  function seriesOptions(chart, width, timeLabel, syncKey) {
    return {
      width,
      height: 210,
      scales: { x: { time: false } },
      axes: [{ label: timeLabel, size: 38 }, { label: chart.unit, size: 64 }],
      legend: { live: true },
      cursor: { ...(syncKey ? { sync: { key: syncKey } } : {}), drag: { x: true, y: false, setScale: true } },
      series: [{ label: 'time', value: (_, v) => fmt(v, 5) }, ...chart.lines.map((line) => ({
        label: line.label, stroke: line.stroke, width: 1.4, dash: line.dash,
        paths: line.stepped ? uPlot.paths.stepped({ align: 1 }) : undefined,
        value: (_, v) => fmt(v, 4),
      }))],
    };
  }

  function syncZoom(source) {
    if (S.zoomSyncing) return;
    S.zoomSyncing = true;
    const { min, max } = source.scales.x;
    for (const plot of S.plots) if (plot !== source) plot.setScale('x', { min, max });
    S.zoomSyncing = false;
    // The shown time window, for people reading the page source and for the browser test.
    Object.assign($('#res-series').dataset, { xMin: fmt(min, 6), xMax: fmt(max, 6) });
  }

  function zoom(action) {
    const plot = S.plots[0];
    if (!plot) return;
    const t = plot.data[0];
    const full = [t[0], t[t.length - 1]];
    let { min, max } = plot.scales.x;
    const span = max - min;
    if (action === 'in') [min, max] = [min + span / 4, max - span / 4];
    else if (action === 'out') [min, max] = [min - span / 2, max + span / 2];
    else if (action === 'left') [min, max] = [min - span / 3, max - span / 3];
    else if (action === 'right') [min, max] = [min + span / 3, max + span / 3];
    else [min, max] = full;
    const width = Math.min(max - min, full[1] - full[0]);
    min = Math.max(full[0], Math.min(min, full[1] - width));
    max = min + width;
    plot.setScale('x', { min, max });
  }

  function resizePlots() {
    const width = Math.max(280, $('#res-series').clientWidth - 4);
    for (const plot of S.plots) if (Math.abs(plot.width - width) > 2) plot.setSize({ width, height: plot.height });
  }

  // -- downloads and re-run

  function downloadReport() {
    const { job, report } = S.result;
    const blob = new Blob([JSON.stringify({ id: job.id, dataset_id: job.dataset_id, request: job.request, report }, null, 2)], { type: 'application/json' });
    const url = URL.createObjectURL(blob);
    const a = el('a', { href: url, download: `${job.id}-report.json` });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 1000);
  }

  /** A new run with the extended model as the controller's model: for simulated data the same
   * plant and settings again, then its analysis; for uploaded data the same data re-analysed. */
  async function rerunWithExtended() {
    const { job, report, meta, sim } = S.result;
    const box = $('#rerun-error');
    const status = $('#rerun-status');
    const progress = $('#rerun-progress');
    clearError(box);
    const ext = report.extended_model;
    const options = { ...(job.request || {}) };
    delete options.dataset_id;
    delete options.model;
    const button = $('#res-rerun');
    button.disabled = true;
    S.rerunning = true;
    try {
      let datasetId = meta.id;
      if (sim?.request) {
        const request = clone(sim.request);
        const plant = await resolveModel(request.plant);
        const simModel = request.model ? await resolveModel(request.model) : plant;
        request.plant = truePlant(plant, simModel, request.mismatches);
        request.model = ext;
        delete request.mismatches;
        request.name = `${sim.id} again, controller model extended by ${job.id}`;
        const accepted = await api('/simulations', { method: 'POST', json: request });
        refreshRunsSoon();
        const done = await trackJob('simulations', accepted.id, progress, status, 'Re-run simulation');
        datasetId = done.dataset_id;
      }
      await submitAnalysis({ dataset_id: datasetId, model: ext, ...options }, progress, status);
      setStatus(status, `Re-run finished: analysis ${S.result.job.id} used the extended model of ${job.id}.`);
    } catch (e) {
      showError(box, e, 'The re-run failed');
      setStatus(status, '');
    } finally {
      S.rerunning = false;
      button.disabled = false;
    }
  }

  // ---------------------------------------------------------------- past runs

  let runsTimer = 0;
  function refreshRunsSoon() {
    clearTimeout(runsTimer);
    runsTimer = setTimeout(() => refreshRuns().catch((e) => showError($('#runs-error'), e, 'Could not list the runs')), 200);
  }

  const STATUS_MARK = { queued: '… queued', running: '▶ running', succeeded: '✓ succeeded', failed: '✗ failed' };

  async function refreshRuns() {
    clearError($('#runs-error'));
    const [analyses, simulations] = await Promise.all([api('/analyses?limit=50'), api('/simulations?limit=50')]);
    const table = (items, kind) => {
      if (!items.length) return el('p', { class: 'hint', text: 'None yet.' });
      return el('table', { class: 'data', dataset: { runs: kind } },
        el('thead', {}, el('tr', {}, ['Id', 'Status', 'Created', 'Dataset', ''].map((h) => el('th', { scope: 'col', text: h })))),
        el('tbody', {}, items.map((job) => el('tr', { dataset: { id: job.id } },
          el('td', { class: 'text' }, el('code', { text: job.id })),
          el('td', { class: 'text', text: `${STATUS_MARK[job.status] || job.status}${job.status === 'running' ? ` ${Math.round(100 * job.progress)} %` : ''}` }),
          el('td', { class: 'text', text: fmtTime(job.created_at) }),
          el('td', { class: 'text' }, job.dataset_id ? el('code', { text: job.dataset_id }) : '—'),
          el('td', {}, el('button', {
            type: 'button', class: 'secondary', text: kind === 'analyses' ? 'Open' : 'Use its data',
            'aria-label': `${kind === 'analyses' ? 'Open analysis' : 'Use the data of simulation'} ${job.id}`,
            disabled: kind === 'simulations' && job.status !== 'succeeded' ? true : null,
            onclick: () => (kind === 'analyses' ? openAnalysis(job.id) : useSimulation(job.id)),
          }))))));
    };
    $('#runs-analyses').replaceChildren(table(analyses.items, 'analyses'));
    $('#runs-simulations').replaceChildren(table(simulations.items, 'simulations'));
    const active = [...analyses.items, ...simulations.items].filter((j) => !DONE_STATES.has(j.status)).length;
    setStatus($('#runs-status'), `${analyses.total} analyses, ${simulations.total} simulations stored${active ? `; ${active} still running (refreshing)` : ''}.`);
    if (active) {
      clearTimeout(runsTimer);
      runsTimer = setTimeout(refreshRunsSoon, 2000);
    }
  }

  async function useSimulation(id) {
    try {
      const sim = await api(`/simulations/${encodeURIComponent(id)}`);
      const meta = await api(`/datasets/${encodeURIComponent(sim.dataset_id)}`);
      setDataset(meta, sim);
      $('#step-analyse').scrollIntoView({ block: 'start' });
    } catch (e) {
      showError($('#runs-error'), e, `Simulation ${id}`);
    }
  }

  // ---------------------------------------------------------------- start

  async function health() {
    try {
      const h = await api('/healthz');
      setStatus($('#health'), `Service ${h.status}${h.reason ? ` (${h.reason})` : ''} · v${h.version} · ${h.workers} workers · ${h.running} running, ${h.queued} queued`);
    } catch (e) {
      setStatus($('#health'), `Service unreachable: ${e.message}`);
    }
  }

  function wire() {
    setupTabs($('#custom-model .tabs'));
    setupTabs($('#step-data .tabs'), (tab) => {
      if (tab.id === 'tab-existing') loadDatasets().catch((e) => showError($('#dataset-error'), e, 'Could not list the datasets'));
    });
    for (const radio of $$('input[name="model-source"]')) {
      radio.addEventListener('change', () => {
        const custom = radio.value === 'custom' && radio.checked;
        $('#custom-model').hidden = !custom;
        $('#preset-wrap').hidden = custom;
        clearError($('#model-error'));
        if (custom) startCustom();
        else usePreset();
      });
    }
    $('#preset-select').addEventListener('change', usePreset);
    $('#panel-model-table').addEventListener('change', customFromTable);
    $('#model-json').addEventListener('input', customFromJson);
    $('#model-save').addEventListener('click', saveCustom);
    $('#mismatch-table').addEventListener('input', (e) => {
      e.target.classList.remove('invalid');
      markMismatches();
    });
    $('#mm-clear').addEventListener('click', () => {
      for (const input of $$('#mismatch-table input')) input.value = input.dataset.default;
      markMismatches();
    });
    $('#mm-paper').addEventListener('click', () => {
      $('#mm-clear').click();
      const gain = $('#mm-1-1-gain');
      gain.value = '0.7692';
      markMismatches();
      gain.focus();
    });
    $('#sim-run').addEventListener('click', runSimulation);
    setupDropZone();
    $('#csv-upload').addEventListener('click', uploadCsv);
    $('#dataset-use').addEventListener('click', useStoredDataset);
    $('#dataset-refresh').addEventListener('click', () => loadDatasets().catch((e) => showError($('#dataset-error'), e, 'Could not list the datasets')));
    $('#an-run').addEventListener('click', runAnalysis);
    $('#res-download-report').addEventListener('click', downloadReport);
    $('#res-rerun').addEventListener('click', rerunWithExtended);
    for (const button of $$('[data-zoom]')) button.addEventListener('click', () => zoom(button.dataset.zoom));
    $('#runs-refresh').addEventListener('click', refreshRunsSoon);
    // Resizing inside the observer's callback would re-trigger it in the same frame.
    let resizeFrame = 0;
    new ResizeObserver(() => {
      cancelAnimationFrame(resizeFrame);
      resizeFrame = requestAnimationFrame(resizePlots);
    }).observe($('#main'));
  }

  async function start() {
    wire();
    health();
    try {
      const [schema] = await Promise.all([api('/openapi.json'), loadPlants('wood-berry')]);
      S.schema = schema;
      renderAnalysisOptions();
    } catch (e) {
      showError($('#app-error'), e, 'The dashboard could not start');
      return;
    }
    updateDataCurrent();
    refreshRunsSoon();
    const wanted = () => /analysis=([\w-]+)/.exec(location.hash)?.[1];
    if (wanted()) openAnalysis(wanted());
    window.addEventListener('hashchange', () => {
      if (wanted() && wanted() !== S.result?.job.id) openAnalysis(wanted());
    });
    document.body.dataset.ready = 'true';
  }

  start();
})();
