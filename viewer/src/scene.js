// The 3D replay: true and estimated paths, GNSS fixes, the target, each obstacle and its
// safety shell where it is at the current step, the NMPC's predicted horizon, and the drone.
// z is up (SPEC 1 frames); metres.
import {
  AmbientLight,
  BufferAttribute,
  BufferGeometry,
  Color,
  CylinderGeometry,
  DirectionalLight,
  Group,
  GridHelper,
  HemisphereLight,
  Line,
  LineBasicMaterial,
  Mesh,
  MeshStandardMaterial,
  PerspectiveCamera,
  Points,
  PointsMaterial,
  Scene,
  SphereGeometry,
  BoxGeometry,
  CircleGeometry,
  MeshBasicMaterial,
  Vector3,
  WebGLRenderer,
} from 'three';
import { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
import { Line2 } from 'three/examples/jsm/lines/Line2.js';
import { LineGeometry } from 'three/examples/jsm/lines/LineGeometry.js';
import { LineMaterial } from 'three/examples/jsm/lines/LineMaterial.js';

export const COLORS = {
  truePath: '#1f6feb',
  travelled: '#0b3d91',
  estimate: '#e36209',
  gnss: '#6e7781',
  gnssRejected: '#d1242f',
  target: '#1a7f37',
  obstacle: '#cf222e',
  shell: '#ff8182',
  horizon: '#8250df',
  drone: '#24292f',
  start: '#57606a',
};

function lineGeometry(points) {
  const geometry = new BufferGeometry();
  geometry.setAttribute('position', new BufferAttribute(points, 3));
  return geometry;
}

// A line drawn `width` CSS pixels wide (WebGL draws plain lines 1 pixel wide).
function fatLine(points, color, width, extra = {}) {
  const geometry = new LineGeometry();
  geometry.setPositions(points);
  const material = new LineMaterial({ color, linewidth: width, ...extra });
  const line = new Line2(geometry, material);
  if (extra.dashed) line.computeLineDistances();
  return line;
}

function pathPoints(columns, K, skipNaN = false) {
  const out = [];
  for (let k = 0; k < K; k++) {
    const x = columns[0][k], y = columns[1][k], z = columns[2][k];
    if (skipNaN && (Number.isNaN(x) || Number.isNaN(y) || Number.isNaN(z))) continue;
    out.push(x, y, z);
  }
  return new Float32Array(out);
}

function makeDrone(span) {
  const drone = new Group();
  const dark = new MeshStandardMaterial({ color: COLORS.drone, roughness: 0.5 });
  const rotorMaterial = new MeshStandardMaterial({ color: '#57606a', transparent: true, opacity: 0.7 });
  const body = new Mesh(new BoxGeometry(span * 0.28, span * 0.28, span * 0.1), dark);
  drone.add(body);
  for (const angle of [Math.PI / 4, (3 * Math.PI) / 4]) {
    const arm = new Mesh(new BoxGeometry(span * 1.0, span * 0.05, span * 0.04), dark);
    arm.rotation.z = angle;
    drone.add(arm);
  }
  for (const [sx, sy] of [[1, 1], [1, -1], [-1, 1], [-1, -1]]) {
    const rotor = new Mesh(new CylinderGeometry(span * 0.18, span * 0.18, span * 0.02, 24), rotorMaterial);
    rotor.rotation.x = Math.PI / 2;  // the cylinder's axis along z
    rotor.position.set((sx * span) / (2 * Math.SQRT2), (sy * span) / (2 * Math.SQRT2), span * 0.05);
    drone.add(rotor);
  }
  // The nose (+x) in the path's colour, so attitude reads at a glance.
  const nose = new Mesh(new BoxGeometry(span * 0.16, span * 0.08, span * 0.08),
    new MeshStandardMaterial({ color: COLORS.truePath }));
  nose.position.set(span * 0.2, 0, 0);
  drone.add(nose);
  return drone;
}

/** Bounds of everything drawn over the whole run: [min Vector3, max Vector3]. */
function sceneBounds(run) {
  const min = new Vector3(Infinity, Infinity, Infinity);
  const max = new Vector3(-Infinity, -Infinity, -Infinity);
  const add = (x, y, z, r = 0) => {
    if (Number.isNaN(x) || Number.isNaN(y) || Number.isNaN(z)) return;
    min.min(new Vector3(x - r, y - r, z - r));
    max.max(new Vector3(x + r, y + r, z + r));
  };
  for (let k = 0; k < run.K; k++) add(run.position[0][k], run.position[1][k], run.position[2][k]);
  const target = run.scenario.target.position;
  add(target[0], target[1], target[2], run.scenario.target.tolerance);
  for (const o of run.obstacles) {
    // The sphere at the start and at the end bound it over the run (constant velocity).
    for (const k of [0, run.K - 1]) add(o.center[0][k], o.center[1][k], o.center[2][k], o.radius);
  }
  return [min, max];
}

// Where the camera starts, seen from the scene's centre: square to the plane in which the path
// swings away from the start-to-target line (so a detour round a sphere shows in profile),
// tilted to look a little down and along the flight.
function homeDirection(run) {
  const up = new Vector3(0, 0, 1);
  const start = new Vector3(run.position[0][0], run.position[1][0], run.position[2][0]);
  const along = new Vector3(...run.scenario.target.position).sub(start);
  if (along.length() < 1e-6) along.set(0, 1, 0);
  along.normalize();
  const swing = new Vector3();
  const p = new Vector3();
  for (let k = 0; k < run.K; k++) {
    p.set(run.position[0][k], run.position[1][k], run.position[2][k]).sub(start);
    swing.add(p.sub(along.clone().multiplyScalar(p.dot(along))));
  }
  let normal = new Vector3().crossVectors(along, swing);
  if (normal.length() < 1e-6 * Math.max(swing.length(), 1)) normal = new Vector3().crossVectors(up, along);
  if (normal.length() < 1e-6) normal.set(1, 0, 0);
  normal.normalize();
  if (normal.z < 0 || (Math.abs(normal.z) < 1e-6 && normal.x > 0)) normal.negate();
  // Never straight down or level: keep the ground in sight at an angle.
  const direction = normal.multiplyScalar(0.85).add(along.multiplyScalar(-0.35)).add(up.clone().multiplyScalar(0.3));
  direction.normalize();
  // Keep the ground in sight at an angle: neither level nor straight down.
  const horizontal = Math.hypot(direction.x, direction.y) > 1e-6
    ? new Vector3(direction.x, direction.y, 0).normalize() : new Vector3(0, -1, 0);
  const elevation = Math.min(Math.max(Math.asin(direction.z), 0.45), 0.8);  // rad
  return horizontal.multiplyScalar(Math.cos(elevation)).add(new Vector3(0, 0, Math.sin(elevation)));
}

// How far from `center` along `direction` the camera must stand for every point to be in view
// (vertical field of view fov, aspect width / height), with a small margin.
function fitDistance(points, center, direction, fov, aspect) {
  const forward = direction.clone().negate();  // camera looks along -direction
  const right = new Vector3().crossVectors(forward, new Vector3(0, 0, 1)).normalize();
  const upward = new Vector3().crossVectors(right, forward);
  const tanV = Math.tan((fov * Math.PI) / 360), tanH = tanV * aspect;
  let distance = 0;
  const d = new Vector3();
  for (const point of points) {
    d.copy(point).sub(center);
    const towardCamera = d.dot(direction);
    distance = Math.max(distance,
      towardCamera + Math.abs(d.dot(right)) / tanH,
      towardCamera + Math.abs(d.dot(upward)) / tanV);
  }
  return distance * 1.08;
}

export class Replay {
  constructor(container, run) {
    this.run = run;
    this.container = container;
    this.renderer = new WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.renderer.setClearColor(new Color('#f6f8fa'));
    container.appendChild(this.renderer.domElement);

    const scene = (this.scene = new Scene());
    scene.add(new HemisphereLight('#ffffff', '#b0b0b0', 1.6));
    scene.add(new AmbientLight('#ffffff', 0.4));
    const sun = new DirectionalLight('#ffffff', 1.4);
    sun.position.set(-5, -8, 12);
    scene.add(sun);

    const [min, max] = sceneBounds(run);
    const center = min.clone().add(max).multiplyScalar(0.5);
    const size = Math.max(max.clone().sub(min).length(), 1);
    this.size = size;

    // Ground grid (1 m cells) under everything, in the x-y plane.
    const extent = Math.ceil(Math.max(max.x - min.x, max.y - min.y) + 4);
    const grid = new GridHelper(extent, extent, '#8c959f', '#d0d7de');
    grid.rotation.x = Math.PI / 2;
    grid.position.set(Math.round(center.x), Math.round(center.y), Math.min(0, Math.floor(min.z)));
    scene.add(grid);

    const K = run.K;
    // True path: the whole flight faint, the part flown so far strong.
    const truePoints = pathPoints(run.position, K);
    this.lines = [];
    const addLine = (line) => { this.lines.push(line); scene.add(line); return line; };
    addLine(fatLine(truePoints, COLORS.truePath, 2, { transparent: true, opacity: 0.35 }));
    this.travelled = addLine(fatLine(truePoints, COLORS.travelled, 3.5));
    // Its shadow on the ground, and each sphere's, give the eye the depth a screen lacks.
    const groundZ = grid.position.z + 0.01;
    const shadow = truePoints.slice();
    for (let i = 2; i < shadow.length; i += 3) shadow[i] = groundZ;
    addLine(fatLine(shadow, '#8c959f', 1.5, { transparent: true, opacity: 0.6 }));

    if (run.hasEstimate) {
      addLine(fatLine(pathPoints(run.estimate, K, true), COLORS.estimate, 2,
        { dashed: true, dashSize: Math.max(0.1, size * 0.008), gapSize: Math.max(0.06, size * 0.005) }));
    }

    if (run.gnssSteps.length > 0) {
      const accepted = [], rejected = [];
      for (const k of run.gnssSteps) {
        const p = [run.gnss[0][k], run.gnss[1][k], run.gnss[2][k]];
        (run.gnssAccepted && run.gnssAccepted[k] === 0 ? rejected : accepted).push(...p);
      }
      const dotSize = Math.max(0.04, size * 0.004);
      if (accepted.length) {
        scene.add(new Points(lineGeometry(new Float32Array(accepted)),
          new PointsMaterial({ color: COLORS.gnss, size: dotSize, transparent: true, opacity: 0.6 })));
      }
      if (rejected.length) {
        scene.add(new Points(lineGeometry(new Float32Array(rejected)),
          new PointsMaterial({ color: COLORS.gnssRejected, size: dotSize * 2 })));
      }
    }

    // Start and target.
    const start = new Mesh(new SphereGeometry(Math.max(0.08, size * 0.006), 16, 12),
      new MeshStandardMaterial({ color: COLORS.start }));
    start.position.set(run.position[0][0], run.position[1][0], run.position[2][0]);
    scene.add(start);
    const target = run.scenario.target;
    const targetBall = new Mesh(new SphereGeometry(Math.max(target.tolerance, 0.12), 24, 16),
      new MeshStandardMaterial({ color: COLORS.target, transparent: true, opacity: 0.55 }));
    targetBall.position.set(...target.position);
    scene.add(targetBall);
    const post = new Line(lineGeometry(new Float32Array([
      target.position[0], target.position[1], grid.position.z,
      target.position[0], target.position[1], target.position[2]])),
    new LineBasicMaterial({ color: COLORS.target }));
    scene.add(post);

    // Obstacles: the sphere itself and its safety shell r + r_s, moved every step.
    const rs = run.scenario.safety_margin;
    this.obstacleMeshes = run.obstacles.map((o) => {
      const group = new Group();
      group.add(new Mesh(new SphereGeometry(o.radius, 40, 24),
        new MeshStandardMaterial({ color: COLORS.obstacle, roughness: 0.6, transparent: true, opacity: 0.8 })));
      if (rs > 0) {
        group.add(new Mesh(new SphereGeometry(o.radius + rs, 40, 24),
          new MeshStandardMaterial({ color: COLORS.shell, transparent: true, opacity: 0.18, depthWrite: false })));
      }
      scene.add(group);
      const disk = new Mesh(new CircleGeometry(o.radius, 48),
        new MeshBasicMaterial({ color: '#8c959f', transparent: true, opacity: 0.35, depthWrite: false }));
      disk.position.z = groundZ;
      scene.add(disk);
      return { group, disk };
    });

    // The NMPC's plan at the current step.
    if (run.horizon) {
      const stages = run.horizon.stages;
      this.horizonLine = addLine(fatLine(new Float32Array(Math.max(stages, 2) * 3), COLORS.horizon, 3));
      this.horizonLine.frustumCulled = false;  // its points change every step
      this.horizonPoints = new Points(lineGeometry(new Float32Array(stages * 3)),
        new PointsMaterial({ color: COLORS.horizon, size: Math.max(0.08, size * 0.008) }));
      scene.add(this.horizonPoints);
    }

    this.drone = makeDrone(Math.min(Math.max(size * 0.045, 0.4), 1.5));
    scene.add(this.drone);

    const camera = (this.camera = new PerspectiveCamera(45, 1, size / 200, size * 20));
    camera.up.set(0, 0, 1);
    const direction = homeDirection(run);
    const aspect = Math.max(container.clientWidth, 10) / Math.max(container.clientHeight, 10);
    const fitPoints = [];
    const every = Math.max(1, Math.floor(run.K / 200));
    for (let k = 0; k < run.K; k += every) fitPoints.push(new Vector3(run.position[0][k], run.position[1][k], run.position[2][k]));
    fitPoints.push(new Vector3(...run.scenario.target.position));
    for (const o of run.obstacles) {
      for (const k of [0, run.K - 1]) {
        for (const axis of [[1, 0, 0], [0, 1, 0], [0, 0, 1]]) {
          for (const sign of [-1, 1]) {
            fitPoints.push(new Vector3(o.center[0][k], o.center[1][k], o.center[2][k])
              .add(new Vector3(...axis).multiplyScalar(sign * o.radius)));
          }
        }
      }
    }
    const distance = Math.max(fitDistance(fitPoints, center, direction, 45, aspect), size * 0.3);
    this.home = { center, position: center.clone().add(direction.multiplyScalar(distance)) };
    camera.position.copy(this.home.position);
    this.controls = new OrbitControls(camera, this.renderer.domElement);
    this.controls.target.copy(center);
    this.controls.enableDamping = false;
    this.controls.addEventListener('change', () => this.render());
    this.controls.update();

    this.step = -1;
    this.resize();
    new ResizeObserver(() => this.resize()).observe(container);
  }

  resetView() {
    this.camera.position.copy(this.home.position);
    this.controls.target.copy(this.home.center);
    this.controls.update();
    this.render();
  }

  resize() {
    const width = Math.max(this.container.clientWidth, 10);
    const height = Math.max(this.container.clientHeight, 10);
    this.renderer.setSize(width, height, false);
    for (const line of this.lines) line.material.resolution.set(width, height);
    this.camera.aspect = width / height;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  setStep(k) {
    const run = this.run;
    this.step = k;
    this.drone.position.set(run.position[0][k], run.position[1][k], run.position[2][k]);
    if (run.attitude) {
      // Thrust along R e_z = (cos(phi) sin(theta), -sin(phi), cos(phi) cos(theta)) (SPEC 1):
      // R = Ry(theta) Rx(phi), three.js order 'YXZ'.
      this.drone.rotation.set(run.attitude[0][k], run.attitude[1][k], 0, 'YXZ');
    }
    this.travelled.geometry.instanceCount = k;  // segments 0..k-1: the path up to step k
    run.obstacles.forEach((o, j) => {
      this.obstacleMeshes[j].group.position.set(o.center[0][k], o.center[1][k], o.center[2][k]);
      this.obstacleMeshes[j].disk.position.x = o.center[0][k];
      this.obstacleMeshes[j].disk.position.y = o.center[1][k];
    });
    if (this.horizonLine) {
      const { stages, flat } = run.horizon;
      const plan = flat.subarray(k * stages * 3, (k + 1) * stages * 3);
      // A diverged run's plan holds NaN (horizon.csv's nan cells): nothing to draw, and
      // three.js would log an error per frame computing its bounding sphere.
      const drawable = plan.every(Number.isFinite);
      this.horizonLine.visible = drawable;
      this.horizonPoints.visible = drawable;
      if (!drawable) {
        this.render();
        return;
      }
      // In place: the fat line's segments are (start, end) pairs, 6 floats each.
      const segments = this.horizonLine.geometry.getAttribute('instanceStart').data;
      for (let i = 0; i + 1 < Math.max(stages, 2); i++) {
        const a = Math.min(i, stages - 1), b = Math.min(i + 1, stages - 1);
        segments.array.set(plan.subarray(a * 3, a * 3 + 3), i * 6);
        segments.array.set(plan.subarray(b * 3, b * 3 + 3), i * 6 + 3);
      }
      segments.needsUpdate = true;
      const attribute = this.horizonPoints.geometry.getAttribute('position');
      attribute.array.set(plan);
      attribute.needsUpdate = true;
      this.horizonPoints.geometry.computeBoundingSphere();
    }
    this.render();
  }

  /** The drone's position now (for tests and the readout). */
  dronePosition() {
    return { x: this.drone.position.x, y: this.drone.position.y, z: this.drone.position.z };
  }

  render() {
    this.renderer.render(this.scene, this.camera);
  }
}
