// sidestep's report page: reads the run inlined by the CLI and draws the replay, the plots
// and the summary; or, for index.html, the table comparing several runs.
import './style.css';
import { buildRun, fmt, readPageData, stepAt } from './data.js';
import { COLORS, Replay } from './scene.js';
import { LinkedPlots } from './plots.js';
import { renderIndex } from './index_page.js';
import { el } from './dom.js';

function badge(ok, text, title) {
  return el('span', { class: `badge ${ok ? 'good' : 'bad'}`, text, title });
}

function outcomeBadges(summary, scenario) {
  const reached = summary.reached
    ? badge(true, `✓ Reached the target in ${fmt(summary.time_to_target, 2, 's')}`,
      `within ${scenario.target.tolerance} m of it, and still there at the end`)
    : badge(false, summary.time_to_target != null ? `✗ Left the target (first reached at ${fmt(summary.time_to_target, 2, 's')})` : '✗ Did not reach the target',
      `final error ${fmt(summary.final_position_error, 3, 'm')}`);
  const items = [reached];
  if (summary.min_clearance !== null && summary.min_clearance !== undefined) {
    items.push(summary.collision
      ? badge(false, `✗ Collision (min clearance ${fmt(summary.min_clearance, 3, 'm')})`, 'the true position entered a sphere')
      : badge(true, `✓ No collision (min clearance ${fmt(summary.min_clearance, 2, 'm')})`, 'closest approach of the true position to any sphere surface'));
  } else {
    items.push(el('span', { class: 'badge neutral', text: 'No obstacles' }));
  }
  items.push(summary.deadline_misses > 0
    ? badge(false, `${summary.deadline_misses} deadline miss${summary.deadline_misses === 1 ? '' : 'es'}`, 'steps whose solve took longer than dt')
    : badge(true, '✓ Every solve within dt', `median ${fmt(summary.solve_time_ms.median, 3, 'ms')}`));
  const warnings = summary.warnings || [];
  if (warnings.length) {
    items.push(el('span', { class: 'badge warn', text: `⚠ ${warnings.length} warning${warnings.length === 1 ? '' : 's'}`, title: warnings.join('\n') }));
  }
  return items;
}

/** summary.json's warnings (the scenario's, then the flight's), in full under the header. */
function warningList(summary) {
  const warnings = summary.warnings || [];
  if (!warnings.length) return '';
  return el('ul', { class: 'warnings', id: 'warnings' }, ...warnings.map((text) => el('li', { text: `warning: ${text}` })));
}

/** [status, steps] for each status word of the run, the most frequent first. */
function statusCounts(status) {
  const counts = new Map();
  for (const word of status || []) counts.set(word, (counts.get(word) || 0) + 1);
  return [...counts].sort((a, b) => b[1] - a[1] || (a[0] < b[0] ? -1 : 1));
}

function summaryTable(summary, scenario, run) {
  const table = el('table', { class: 'summary-table' });
  const section = (title) => table.append(el('tr', {}, el('th', { colspan: '2', class: 'section', text: title })));
  const row = (label, value, title = '') => table.append(el('tr', { title }, el('td', { text: label }), el('td', { class: 'num', text: value })));
  section('Outcome');
  row('reached', summary.reached ? 'yes' : 'no');
  row('time to target', fmt(summary.time_to_target, 2, 's'), `first time within ${scenario.target.tolerance} m`);
  row('final position error', fmt(summary.final_position_error, 3, 'm'));
  row('collision', summary.collision ? 'YES' : 'no');
  row('min clearance', fmt(summary.min_clearance, 3, 'm'), 'min over steps and spheres of ||p − c|| − r');
  section('Path');
  row('path length', fmt(summary.path_length, 2, 'm'), 'up to the time to target');
  row('straight line', fmt(summary.straight_line_distance, 2, 'm'));
  if (summary.shortest_path_length !== undefined) {
    // null: the planner found no route (an enclosed target, or beyond its search budget).
    row('shortest route', summary.shortest_path_length === null ? 'no route' : fmt(summary.shortest_path_length, 2, 'm'),
        'around the spheres inflated by r_s');
  }
  section('Controller');
  row('solve time median / p99', `${fmt(summary.solve_time_ms.median, 3)} / ${fmt(summary.solve_time_ms.p99, 3)} ms`);
  row('solve time max', fmt(summary.solve_time_ms.max, 3, 'ms'));
  row('deadline misses', String(summary.deadline_misses), `steps with solve time > dt = ${scenario.dt * 1000} ms`);
  if (summary.steps_not_converged !== undefined) row('steps not converged', String(summary.steps_not_converged));
  for (const [status, n] of statusCounts(run.status)) row(`status ${status}`, String(n), 'steps with this status (trajectory.csv)');
  if (summary.fallbacks) {
    row('fallbacks shifted / braking', `${summary.fallbacks.shifted_plan} / ${summary.fallbacks.braking}`,
      'what replaced a failed solve (status fallback): the previous plan shifted, or a braking plan');
  }
  if (summary.time_limit_hits !== undefined) row('time limit hits', String(summary.time_limit_hits), 'solves stopped by the solver\'s time limit');
  row('input bound violations', String(summary.input_bound_violations));
  if (summary.max_constraint_violation !== undefined) {
    // null: not a number (a run whose plans were NaN, e.g. from a runaway estimate).
    const violation = summary.max_constraint_violation;
    row('max constraint violation', violation === null ? '–' : `${violation.toExponential(2)} m²`);
  }
  const e = summary.estimation;
  if (e) {
    section('Estimation (EKF on GNSS)');
    row('position RMSE', fmt(e.position_rmse, 3, 'm'), 'estimate vs truth, 3D');
    row('GNSS RMSE', fmt(e.gnss_rmse, 3, 'm'), 'raw fixes vs truth, 3D');
    row('NEES mean', fmt(e.nees_mean, 2), 'the full state: consistent ≈ its dimension');
    if (e.nis_mean !== undefined) row('NIS mean', fmt(e.nis_mean, 2), 'consistent ≈ 3');
    if (e.gnss_fixes !== undefined) row('fixes / rejected', `${e.gnss_fixes} / ${e.gnss_rejected}`);
    if (e.filter_resets !== undefined) row('filter resets', String(e.filter_resets));
  }
  return table;
}

/** What the scene draws, and only that (no rejected fixes, no shell of 0 m). */
function legend(run) {
  const rejected = run.gnssAccepted ? run.gnssSteps.some((k) => run.gnssAccepted[k] === 0) : false;
  const margin = run.scenario.safety_margin;
  const controller = run.scenario.controller.type === 'nmpc' ? 'NMPC' : 'linear MPC';
  const items = [
    ['line', COLORS.travelled, 'true path (flown so far; faint: the rest)'],
    ...(run.hasEstimate ? [['dash', COLORS.estimate, 'EKF estimate']] : []),
    ...(run.gnssSteps.length ? [['dot', COLORS.gnss, 'GNSS fix']] : []),
    ...(rejected ? [['dot', COLORS.gnssRejected, 'GNSS fix rejected']] : []),
    ['ball', COLORS.target, `target (±${run.scenario.target.tolerance} m)`],
    ['ball', COLORS.start, 'start'],
    ...(run.obstacles.length ? [['ball', COLORS.obstacle, 'obstacle']] : []),
    ...(run.obstacles.length && margin > 0 ? [['ball', COLORS.shell, `safety shell (+${margin} m)`]] : []),
    ...(run.horizon ? [['line', COLORS.horizon, `${controller} predicted horizon`]] : []),
    ['ball', COLORS.drone, 'drone (nose blue)'],
  ];
  return el('ul', { class: 'legend' }, ...items.map(([kind, color, text]) =>
    el('li', {}, el('span', { class: `swatch ${kind}`, style: `--c:${color}` }), text)));
}

function describeRun(run) {
  const s = run.scenario;
  const n = run.obstacles.length;
  const moving = run.obstacles.filter((o) => o.velocity.some((v) => v !== 0)).length;
  const parts = [
    s.model === 'thrust_attitude' ? 'thrust-attitude UAV' : 'double integrator',
    `flown by the ${s.controller.type === 'nmpc' ? 'NMPC' : 'linear MPC'} (N = ${s.controller.horizon}, dt = ${s.dt} s)`,
    n === 0 ? 'no obstacles' : `${n} sphere${n > 1 ? 's' : ''}${moving ? ` (${moving} moving)` : ''}, safety margin ${s.safety_margin} m`,
    s.estimator.type === 'ekf' ? `EKF on ${s.estimator.gnss.rate} Hz GNSS (σ ${s.estimator.gnss.sigma} m)` : 'true state fed back',
  ];
  return `${parts.join(' · ')}. ${run.K} step${run.K === 1 ? '' : 's'}, ${fmt(run.K * s.dt, 2, 's')}.`;
}

function renderReport(root, data) {
  const run = buildRun(data);
  const s = run.scenario;
  document.title = `sidestep · ${run.name}`;

  const header = el('header', { class: 'top' },
    el('div', { class: 'title' }, el('h1', {}, el('span', { class: 'brand', text: 'sidestep' }), ` ${run.name}`),
      el('p', { class: 'lede', text: s.description || describeRun(run) }),
      s.description ? el('p', { class: 'lede small', text: describeRun(run) }) : ''),
    el('div', { class: 'badges' }, ...outcomeBadges(run.summary, s)), warningList(run.summary));

  const view = el('div', { class: 'view3d', id: 'view3d' });
  const help = el('p', { class: 'help', text: 'Drag to orbit, scroll to zoom, right-drag to pan. Space: play/pause; ←/→: step.' });
  const play = el('button', { id: 'play', type: 'button', text: '▶ Play', title: 'Play / pause (space)' });
  const slider = el('input', { id: 'time-slider', type: 'range', min: '0', max: String(run.K - 1), step: '1', value: '0', 'aria-label': 'time' });
  const clock = el('span', { id: 'clock', class: 'clock' });
  const speed = el('select', { id: 'speed', title: 'replay speed' },
    ...[0.25, 0.5, 1, 2, 4, 8].map((v) => el('option', { value: String(v), text: `${v}×` })));
  speed.value = '1';
  const reset = el('button', { id: 'reset-view', type: 'button', text: 'Reset view' });
  const controls = el('div', { class: 'controls' }, play, slider, clock, speed, reset);
  const now = el('div', { class: 'now', id: 'now' });

  const stage = el('section', { class: 'stage' }, el('div', { class: 'view-wrap' }, view, legend(run)), controls, help);
  const side = el('aside', { class: 'side' }, el('h2', { text: 'At the slider' }), now, el('h2', { text: 'Summary' }), summaryTable(run.summary, s, run));
  const plots = el('div', { class: 'plots', id: 'plots' });
  root.append(header, el('main', { class: 'layout' }, stage, side),
    el('h2', { class: 'plots-title', text: 'Plots (click one to move the replay there)' }), plots,
    el('footer', { text: 'Written by sidestep from trajectory.csv, summary.json, scenario.json and horizon.csv of this run folder.' }));

  let replay = null;
  try {
    replay = new Replay(view, run);
  } catch (error) {
    view.append(el('p', { class: 'no-webgl', text: `The 3D replay needs WebGL, which this browser did not give (${error.message}). The plots below still work.` }));
  }
  let step = 0;
  const linked = new LinkedPlots(plots, run, (t) => setStep(stepAt(run, t)));

  function updateNow(k) {
    const p = run.position.map((c) => c[k]);
    const v = run.velocity.map((c) => c[k]);
    const rows = [
      ['t', `${run.t[k].toFixed(2)} s (step ${k})`],
      ['position', `[${p.map((x) => x.toFixed(2)).join(', ')}] m`],
      ['speed', `${Math.hypot(...v).toFixed(2)} m/s`],
      ['distance to target', `${Math.hypot(...p.map((x, a) => x - s.target.position[a])).toFixed(2)} m`],
    ];
    if (run.obstacles.length) {
      let best = Infinity;
      run.obstacles.forEach((o) => {
        best = Math.min(best, Math.hypot(p[0] - o.center[0][k], p[1] - o.center[1][k], p[2] - o.center[2][k]) - o.radius);
      });
      rows.push(['clearance (nearest)', `${best.toFixed(2)} m`]);
    }
    rows.push(['input u', `[${run.input.map((c) => c[k].toFixed(3)).join(', ')}]`]);
    rows.push(['solver', `${run.status[k]}, ${run.iterations[k]} it, ${run.solveMs[k].toFixed(3)} ms`]);
    now.replaceChildren(el('table', { class: 'now-table' }, ...rows.map(([a, b]) => el('tr', {}, el('td', { text: a }), el('td', { class: 'num', text: b })))));
    clock.textContent = `t = ${run.t[k].toFixed(2)} / ${(run.t[run.K - 1]).toFixed(2)} s`;
  }

  function setStep(k) {
    step = Math.min(run.K - 1, Math.max(0, k));
    slider.value = String(step);
    if (replay) replay.setStep(step);
    linked.setTime(run.t[step]);
    updateNow(step);
    api.step = step;
    api.time = run.t[step];
  }

  // Playback: real time times the chosen speed.
  let playing = false, last = 0, clockTime = 0;
  function frame(now) {
    if (!playing) return;
    const elapsed = (now - last) / 1000;
    last = now;
    clockTime += elapsed * Number(speed.value);
    const k = stepAt(run, clockTime);
    if (k >= run.K - 1) {
      setStep(run.K - 1);
      setPlaying(false);
      return;
    }
    if (k !== step) setStep(k);
    requestAnimationFrame(frame);
  }
  function setPlaying(on) {
    playing = on;
    play.textContent = on ? '❚❚ Pause' : '▶ Play';
    if (on) {
      if (step >= run.K - 1) setStep(0);
      clockTime = run.t[step];
      last = performance.now();
      requestAnimationFrame(frame);
    }
  }
  play.addEventListener('click', () => setPlaying(!playing));
  slider.addEventListener('input', () => { setPlaying(false); setStep(Number(slider.value)); });
  reset.addEventListener('click', () => replay && replay.resetView());
  document.addEventListener('keydown', (event) => {
    if (event.target instanceof HTMLSelectElement) return;
    if (event.code === 'Space') { event.preventDefault(); setPlaying(!playing); }
    if (event.target === slider) return;  // the slider handles its own arrow keys
    if (event.key === 'ArrowRight') setStep(step + 1);
    if (event.key === 'ArrowLeft') setStep(step - 1);
  });

  // For the browser tests and for anyone scripting the page from the console.
  const api = {
    kind: 'report',
    steps: run.K,
    step: 0,
    time: 0,
    webgl: replay !== null,
    setStep: (k) => setStep(k),
    drone: () => (replay ? replay.dronePosition() : null),
    plots: () => linked.describe(),
    ready: false,
  };
  window.sidestep = api;
  setStep(0);
  api.ready = true;
  api.readyAt = performance.now();
}

function main() {
  const root = document.getElementById('app') || document.body;
  try {
    const data = readPageData();
    if (data.kind === 'index') renderIndex(root, data);
    else renderReport(root, data);
  } catch (error) {
    root.append(el('p', { class: 'fatal', text: `This report could not be drawn: ${error.message}` }));
    throw error;
  }
}

main();
