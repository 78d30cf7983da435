// The linked plots: each a uPlot chart over t with a marker at the replay's time; clicking a
// chart moves the replay there; hovering one shows the cursor on all.
import uPlot from 'uplot';
import 'uplot/dist/uPlot.min.css';
import { COLORS } from './scene.js';
import { clearance } from './data.js';

const AXIS_COLORS = ['#cf222e', '#1a7f37', '#0969da'];
const OBSTACLE_COLORS = ['#cf222e', '#bf8700', '#8250df', '#1b7c83', '#bc4c00', '#6639ba', '#953800', '#116329'];

function toArray(column) {
  const out = new Array(column.length);
  for (let i = 0; i < column.length; i++) out[i] = Number.isNaN(column[i]) ? null : column[i];
  return out;
}

function constant(K, value) {
  return new Array(K).fill(value);
}

const lineSeries = (label, stroke, extra = {}) => ({ label, stroke, width: 1.5, points: { show: false }, ...extra });
const limitSeries = (label, stroke) => lineSeries(label, stroke, { width: 1, dash: [6, 4] });
const dotSeries = (label, stroke, size = 4) => ({
  label,
  stroke,
  fill: stroke,
  paths: () => null,
  points: { show: true, size, stroke, fill: stroke },
});

/** [min, max] of the finite values of some arrays (null when there are none). */
function extent(arrays) {
  let lo = Infinity, hi = -Infinity;
  for (const values of arrays) {
    for (const v of values) {
      if (v === null || v === undefined || !Number.isFinite(v)) continue;
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
  }
  return lo <= hi ? [lo, hi] : null;
}

/**
 * The y range of a position plot (data: [t, truth, estimate, +3σ, −3σ, GNSS] or fewer): the
 * values, and the 3-sigma band as far as one span of them beyond (a diverged filter's band of
 * 1e15 m made the truth a flat line), with a margin of 5 %.
 */
function positionRange(data) {
  const hasBand = data.length >= 5;
  const values = extent(hasBand ? [data[1], data[2], ...data.slice(5)] : data.slice(1));
  if (!values) return null;
  const span = Math.max(values[1] - values[0], 1);
  const band = hasBand ? extent([data[3], data[4]]) : null;
  let lo = values[0], hi = values[1];
  if (band) {
    lo = Math.max(Math.min(lo, band[0]), values[0] - span);
    hi = Math.min(Math.max(hi, band[1]), values[1] + span);
  }
  const pad = 0.05 * (hi - lo);
  return [lo - pad, hi + pad];
}

/** Width of a y axis for its tick labels (a fixed width cut "10,000" to "0,000"). */
function axisSize(self, values) {
  if (!values) return 52;
  const longest = values.reduce((n, v) => Math.max(n, String(v).length), 0);
  return Math.max(52, 14 + 7 * longest);
}

/** The plots to draw for a run: [{ id, title, unit, series: [...], data: [t, ...], ... }]. */
export function plotSpecs(run) {
  const K = run.K;
  const t = Array.from(run.t);
  const specs = [];
  const s = run.scenario;

  // Position per axis: truth, estimate and its 3-sigma band, GNSS fixes.
  ['x', 'y', 'z'].forEach((axis, a) => {
    const series = [lineSeries(`true p${axis}`, COLORS.truePath)];
    const data = [t, toArray(run.position[a])];
    const bands = [];
    if (run.hasEstimate) {
      const est = run.estimate[a], std = run.estimateStd[a];
      const hi = new Array(K), lo = new Array(K);
      for (let k = 0; k < K; k++) {
        const ok = !Number.isNaN(est[k]) && !Number.isNaN(std[k]);
        hi[k] = ok ? est[k] + 3 * std[k] : null;
        lo[k] = ok ? est[k] - 3 * std[k] : null;
      }
      series.push(lineSeries(`estimate p${axis}`, COLORS.estimate, { dash: [5, 3] }));
      data.push(toArray(est));
      series.push(lineSeries('+3σ', 'rgba(227,98,9,0.35)', { width: 1 }));
      data.push(hi);
      series.push(lineSeries('−3σ', 'rgba(227,98,9,0.35)', { width: 1 }));
      data.push(lo);
      bands.push({ series: [3, 4], fill: 'rgba(227,98,9,0.14)' });
    }
    if (run.gnssSteps.length > 0) {
      series.push(dotSeries('GNSS fix', COLORS.gnss, 3));
      data.push(toArray(run.gnss[a]));
    }
    specs.push({ id: `position-${axis}`, title: `Position ${axis}`, unit: 'm', series, data, bands, yRange: positionRange(data) });
  });

  specs.push({
    id: 'velocity',
    title: 'Velocity (true)',
    unit: 'm/s',
    series: ['x', 'y', 'z'].map((axis, a) => lineSeries(`v${axis}`, AXIS_COLORS[a])),
    data: [t, ...run.velocity.map(toArray)],
  });

  const thrustAttitude = s.model === 'thrust_attitude';
  const inputNames = thrustAttitude
    ? [['Thrust T', 'm/s²'], ['Roll reference φ_ref', 'rad'], ['Pitch reference θ_ref', 'rad']]
    : [['Acceleration a_x', 'm/s²'], ['Acceleration a_y', 'm/s²'], ['Acceleration a_z', 'm/s²']];
  const bounds = s.controller.input_bounds;
  inputNames.forEach(([name, unit], i) => {
    specs.push({
      id: `input-${i + 1}`,
      title: `Input u${i + 1}: ${name}`,
      unit,
      series: [lineSeries(`u${i + 1}`, AXIS_COLORS[i]), limitSeries('min', '#57606a'), limitSeries('max', '#57606a')],
      data: [t, toArray(run.input[i]), constant(K, bounds.min[i]), constant(K, bounds.max[i])],
    });
  });

  if (run.obstacles.length > 0) {
    const series = run.obstacles.map((o, j) => lineSeries(`obstacle ${j}`, OBSTACLE_COLORS[j % OBSTACLE_COLORS.length]));
    const data = [t, ...run.obstacles.map((o, j) => Array.from(clearance(run, j)))];
    series.push(limitSeries(`safety radius r_s = ${s.safety_margin} m`, '#bf8700'));
    data.push(constant(K, s.safety_margin));
    series.push(limitSeries('surface (collision below)', '#cf222e'));
    data.push(constant(K, 0));
    specs.push({ id: 'clearance', title: 'Clearance to each obstacle ‖p − c‖ − r', unit: 'm', series, data });
  }

  {
    const limitMs = s.controller.solver.time_limit * 1000;
    const deadlineMs = s.dt * 1000;
    const floor = 1e-3;
    const series = [lineSeries('solve time', '#0969da', { width: 1 }), limitSeries(`solver time limit ${limitMs} ms`, '#cf222e')];
    const data = [t, Array.from(run.solveMs, (v) => Math.max(v, floor)), constant(K, limitMs)];
    if (Math.abs(deadlineMs - limitMs) > 1e-9) {
      series.push(limitSeries(`step deadline dt = ${deadlineMs} ms`, '#bf8700'));
      data.push(constant(K, deadlineMs));
    }
    specs.push({ id: 'solve-time', title: 'Controller solve time (log scale)', unit: 'ms', series, data, log: true });
  }

  if (run.gnssSteps.length > 0 && run.innovation) {
    specs.push({
      id: 'innovation',
      title: 'GNSS innovation z − p̂ (before update)',
      unit: 'm',
      series: ['x', 'y', 'z'].map((axis, a) => dotSeries(`ν${axis}`, AXIS_COLORS[a], 3)),
      data: [t, ...run.innovation.map(toArray)],
    });
  }
  if (run.gnssSteps.length > 0 && run.nis) {
    const accepted = new Array(K).fill(null), rejected = new Array(K).fill(null);
    // Drawn within [1e-6, 1e12] on the log axis: uPlot's log splits throw (RangeError) or hang
    // over ranges like 1e-26..20, which a diverged filter's NIS reaches.
    const [lowest, highest] = [1e-6, 1e12];
    for (const k of run.gnssSteps) {
      const v = Number.isNaN(run.nis[k]) ? null : Math.min(Math.max(run.nis[k], lowest), highest);
      if (run.gnssAccepted && run.gnssAccepted[k] === 0) rejected[k] = v; else accepted[k] = v;
    }
    const gate = s.estimator && s.estimator.nis_gate;
    const series = [dotSeries('NIS (fused)', '#0969da', 3), dotSeries('NIS (rejected)', COLORS.gnssRejected, 5),
      limitSeries('mean of χ²(3) = 3', '#1a7f37')];
    const data = [t, accepted, rejected, constant(K, 3)];
    if (gate) {
      series.push(limitSeries(`gate ${gate} (99.9 %)`, '#cf222e'));
      data.push(constant(K, gate));
    }
    specs.push({ id: 'nis', title: 'GNSS normalised innovation squared (NIS, log scale, within 1e-6..1e12)', unit: '–', series, data, log: true });
  }
  return specs;
}

export class LinkedPlots {
  /** onPick(t) is called when the user clicks a chart at time t. */
  constructor(container, run, onPick) {
    this.run = run;
    this.charts = [];
    this.specs = plotSpecs(run);
    const sync = uPlot.sync('sidestep');
    for (const spec of this.specs) {
      const card = document.createElement('section');
      card.className = 'plot-card';
      card.dataset.plot = spec.id;
      const heading = document.createElement('h3');
      heading.textContent = `${spec.title}${spec.unit && spec.unit !== '–' ? ` [${spec.unit}]` : ''}`;
      const body = document.createElement('div');
      body.className = 'plot-body';
      card.append(heading, body);
      container.appendChild(card);

      const options = {
        width: Math.max(body.clientWidth, 200),
        height: 190,
        cursor: { sync: { key: sync.key }, drag: { x: false, y: false } },
        legend: { live: true },
        scales: { x: { time: false }, y: spec.log ? { distr: 3 } : spec.yRange ? { range: () => spec.yRange } : {} },
        axes: [{ label: 't [s]', labelSize: 14, size: 34 }, { size: axisSize }],
        series: [{ label: 't', value: (u, v) => (v == null ? '–' : v.toFixed(2)) }, ...spec.series],
        bands: spec.bands || [],
      };
      const chart = new uPlot(options, spec.data, body);
      const marker = document.createElement('div');
      marker.className = 'time-marker';
      chart.over.appendChild(marker);
      chart.over.addEventListener('click', (event) => {
        const value = chart.posToVal(event.offsetX, 'x');
        if (Number.isFinite(value)) onPick(value);
      });
      this.charts.push({ chart, marker, body, spec });
    }
    this.time = 0;
    new ResizeObserver(() => this.resize()).observe(container);
  }

  resize() {
    for (const { chart, body } of this.charts) {
      const width = Math.max(body.clientWidth, 200);
      if (Math.abs(width - chart.width) > 1) chart.setSize({ width, height: 190 });
    }
    this.setTime(this.time);
  }

  setTime(t) {
    this.time = t;
    for (const { chart, marker } of this.charts) {
      const x = chart.valToPos(t, 'x');
      marker.style.transform = `translateX(${Math.round(x)}px)`;
    }
  }

  /** What each chart shows, for tests: the x points and each series' non-empty points. */
  describe() {
    return this.charts.map(({ chart, spec }) => ({
      id: spec.id,
      title: spec.title,
      points: chart.data[0].length,
      series: spec.series.map((series, i) => {
        const values = chart.data[i + 1].filter((v) => v !== null && v !== undefined && !Number.isNaN(v));
        return { label: series.label, points: values.length, min: values.reduce((a, b) => Math.min(a, b), Infinity) };
      }),
      markerX: chart.valToPos(this.time, 'x'),
      yRange: [chart.scales.y.min, chart.scales.y.max],
    }));
  }
}
