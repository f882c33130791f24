// What the dashboard's modules find as globals, for the type check (tsconfig.dashboard.json):
// uPlot, vendored in static/vendor/uplot and loaded as a classic script before the modules.
declare const uPlot: any;
