// @ts-check
// The shapes the dashboard reads from the service, for `tsc --noEmit` over the modules' JSDoc
// (tests/dashboard_types.rs). They follow the OpenAPI document's schemas as far as the page
// uses them. No module imports this file at run time: JSDoc refers to it with `import()`.

/**
 * A submodel as the API writes it: a first-order lag, a rational function, or no path.
 * @typedef {{ gain?: number, tau?: number, delay?: number, num?: number[], den?: number[] }} Submodel
 */

/**
 * A model (or plant) in the API's JSON form.
 * @typedef {{ ts: number, inputs?: string[], outputs?: string[],
 *   units?: { time?: string, inputs?: string[], outputs?: string[] },
 *   submodels: Submodel[][], [more: string]: unknown }} Model
 */

/**
 * The units the page writes next to a model's signals (models.js `unitsFor`).
 * @typedef {{ time: string, input: (j: number) => string, output: (i: number) => string }} Units
 */

/**
 * One output of the report's `comparison`.
 * @typedef {{ output: number, fit_model_pct: number | null, fit_extended_pct: number | null,
 *   measured: (number | null)[], model: (number | null)[], extended: (number | null)[] }} OutputComparison
 */

/**
 * One entry of the report's `step_responses`.
 * @typedef {{ submodel: string, time: number[], model: (number | null)[], extended: (number | null)[] }} StepResponse
 */

/**
 * The analysis report (AnalysisReport in the OpenAPI document), as far as the page reads it.
 * @typedef {{ flagged: string[], findings: { submodel: string, causes?: string[], [more: string]: any }[],
 *   extended_model: Model,
 *   comparison?: { held_out: [number, number], samples: number[], outputs: OutputComparison[] },
 *   step_responses?: StepResponse[], [more: string]: any }} Report
 */

/** @typedef {'queued' | 'running' | 'succeeded' | 'failed'} JobStatus */
/** @typedef {{ code: string, message: string, field?: string | null }} ErrorDetail */

/**
 * A job in a listing (JobSummary in the OpenAPI document).
 * @typedef {{ id: string, status: JobStatus, progress: number, created_at: string,
 *   finished_at: string | null, dataset_id: string | null, request?: any, flagged?: string[],
 *   verdicts?: Record<string, string>, error?: ErrorDetail }} JobSummary
 */

/**
 * A job as the service shows it (SimulationView or AnalysisView).
 * @typedef {{ id: string, status: JobStatus, progress: number, stage?: string, request?: any, report?: Report,
 *   dataset_id?: string | null, error?: ErrorDetail, [more: string]: any }} Job
 */

/**
 * A dataset thinned for its charts (DatasetPlot in the OpenAPI document).
 * @typedef {{ id: string, n_samples: number, start: number, end: number, group: number, time: number[],
 *   r: (number | null)[][], u: (number | null)[][], y: (number | null)[][], ym?: (number | null)[][] | null,
 *   residual?: (number | null)[][] | null }} DatasetPlot
 */

/**
 * What a dataset's charts draw from (api.js `plotSource`): the whole record thinned, and the
 * window between two times at the same resolution (null where the whole one holds every sample).
 * @typedef {{ overview: DatasetPlot, window: (min: number, max: number) => Promise<DatasetPlot | null> }} PlotSource
 */

export {};
