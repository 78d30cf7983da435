// The run's files, as the C++ CLI inlined them (io/report_writer.cpp): trajectory.csv and
// horizon.csv as text, summary.json and scenario.json as objects.

export const DATA_FORMAT = 1;

/** The page's JSON data element, parsed. */
export function readPageData(doc = document) {
  const element = doc.getElementById('sidestep-data');
  if (!element) throw new Error('this page has no sidestep data');
  const data = JSON.parse(element.textContent);
  if (data.format !== DATA_FORMAT) {
    throw new Error(`data format ${data.format}; this viewer reads format ${DATA_FORMAT}`);
  }
  return data;
}

/**
 * A CSV text (header row, plain numbers and words, no quoting) as columns:
 * { header: [names], rows: K, num(name) -> Float64Array (NaN where empty), text(name) -> [strings] }.
 */
export function parseCsv(text) {
  const lines = text.split('\n').filter((line) => line.length > 0);
  if (lines.length === 0) return { header: [], rows: 0, has: () => false, num: () => null, text: () => null };
  const header = lines[0].split(',');
  const rows = lines.length - 1;
  const cells = new Array(rows);
  for (let r = 0; r < rows; r++) cells[r] = lines[r + 1].split(',');
  const index = new Map(header.map((name, i) => [name, i]));
  const numbers = new Map();
  return {
    header,
    rows,
    has: (name) => index.has(name),
    num(name) {
      if (!index.has(name)) return null;
      if (!numbers.has(name)) {
        const i = index.get(name);
        const column = new Float64Array(rows);
        for (let r = 0; r < rows; r++) {
          const cell = cells[r][i];
          column[r] = cell === undefined || cell === '' ? NaN : Number(cell);
        }
        numbers.set(name, column);
      }
      return numbers.get(name);
    },
    text(name) {
      if (!index.has(name)) return null;
      const i = index.get(name);
      return cells.map((row) => row[i] ?? '');
    },
  };
}

/** Everything the report draws, in one object of typed columns. */
export function buildRun(data) {
  const traj = parseCsv(data.trajectory_csv);
  const scenario = data.scenario;
  const summary = data.summary;
  const K = traj.rows;
  const col = (name) => traj.num(name);
  const triple = (a, b, c) => [col(a), col(b), col(c)];

  const obstacles = (scenario.obstacles || []).map((o, j) => ({
    radius: o.radius,
    velocity: o.velocity,
    center: triple(`obs${j}_x`, `obs${j}_y`, `obs${j}_z`),
  }));

  let horizon = null;
  if (data.horizon_csv) {
    const h = parseCsv(data.horizon_csv);
    const stages = Math.floor((h.header.length - 1) / 3);
    if (h.rows === K && stages > 0) {
      // K x stages x 3, flat, for the line at the current step.
      const flat = new Float32Array(K * stages * 3);
      for (let i = 0; i < stages; i++) {
        for (let a = 0; a < 3; a++) {
          const column = h.num(`p${i}_${'xyz'[a]}`);
          for (let k = 0; k < K; k++) flat[(k * stages + i) * 3 + a] = column[k];
        }
      }
      horizon = { stages, flat };
    }
  }

  const run = {
    name: scenario.name,
    scenario,
    summary,
    K,
    dt: scenario.dt,
    t: col('t'),
    position: triple('px', 'py', 'pz'),
    velocity: triple('vx', 'vy', 'vz'),
    attitude: traj.has('roll') ? [col('roll'), col('pitch')] : null,
    estimate: triple('est_px', 'est_py', 'est_pz'),
    estimateStd: triple('est_std_px', 'est_std_py', 'est_std_pz'),
    input: triple('u1', 'u2', 'u3'),
    solveMs: col('solve_ms'),
    status: traj.text('status'),
    iterations: col('iterations'),
    gnss: triple('gnss_px', 'gnss_py', 'gnss_pz'),
    gnssAccepted: col('gnss_accepted'),
    nis: col('nis'),
    innovation: traj.has('innov_x') ? triple('innov_x', 'innov_y', 'innov_z') : null,
    obstacles,
    horizon,
  };
  run.hasEstimate = run.estimate[0] !== null && run.estimate[0].some((v) => !Number.isNaN(v));
  run.gnssSteps = [];
  if (run.gnss[0]) {
    for (let k = 0; k < K; k++) if (!Number.isNaN(run.gnss[0][k])) run.gnssSteps.push(k);
  }
  return run;
}

/** ||p - c_j|| - r_j per step for obstacle j (true state, true centre). */
export function clearance(run, j) {
  const o = run.obstacles[j];
  const out = new Float64Array(run.K);
  for (let k = 0; k < run.K; k++) {
    const dx = run.position[0][k] - o.center[0][k];
    const dy = run.position[1][k] - o.center[1][k];
    const dz = run.position[2][k] - o.center[2][k];
    out[k] = Math.hypot(dx, dy, dz) - o.radius;
  }
  return out;
}

/** The step nearest to time t (s). */
export function stepAt(run, t) {
  const k = Math.round(t / run.dt);
  return Math.min(run.K - 1, Math.max(0, k));
}

export function fmt(value, digits = 2, unit = '') {
  if (value === null || value === undefined || Number.isNaN(value)) return '–';
  // toFixed writes 1e21 and above in full (a diverged run's NEES of 3e102 as 103 digits).
  const text = typeof value !== 'number' ? String(value)
    : !Number.isFinite(value) || Math.abs(value) < 1e6 ? value.toFixed(digits) : value.toExponential(digits);
  return unit ? `${text} ${unit}` : text;
}
