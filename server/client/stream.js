// The scene stream (/v1/stream): a snapshot of the Gaussians (a real .spz file that Spark loads, plus the
// persistent ids and object ids), then deltas applied to Spark's PackedSplats in place; the TSDF mesh per
// TSDF block (a block's geometry is replaced when it changed, removed when it went away). A sequence gap (a lost frame) or a delta for another base version asks for a resync.
// Layouts: scene_model/_splats.py and server/streaming/_hub.py (docs/streaming.md).
import * as THREE from "three";
import { PackedSplats, SplatMesh } from "@sparkjsdev/spark";

const FRAME_BYTES = 20;  // kind u8, flags u8, reserved u16, seq u32, version u32, published_at f64
const KIND = { SNAPSHOT: 1, DELTA: 2, MESH: 3 };
const POSE_MS = 250, POSE_STEP_M = 0.1;  // the head's position goes out at most 4 times a second, when it moved
const RESYNC_RETRY_MS = 2000;  // a resync still unanswered at an idle tick this long after it is asked for again
const SPLATS_HEADER = 24, DELTA_HEADER = 32, MESH_HEADER = 24, BLOCK_HEAD = 20;
const SH_C0 = 0.28209479177387814;
const HIGHLIGHT = new THREE.Color(1.0, 0.8, 0.2);

// one "CRM1" mesh frame (server/streaming/_mesh_blocks.py) applied to blocks: Map key -> { bytes, mesh }
function applyMeshBlocks(body, blocks, group, material) {
  const dv = new DataView(body.buffer, body.byteOffset, body.byteLength);
  if (dv.getUint32(0, true) !== 0x314d5243) throw new Error("not a CRM1 mesh frame");
  const version = dv.getUint32(4, true), base = dv.getUint32(8, true), n = dv.getUint32(12, true), nRem = dv.getUint32(16, true);
  const drop = (key) => { const b = blocks.get(key); if (b) { group.remove(b.mesh); b.mesh.geometry.dispose(); blocks.delete(key); } };
  if (base === 0) for (const key of [...blocks.keys()]) drop(key);
  let at = MESH_HEADER;
  for (let k = 0; k < n; k++) {
    const key = `${dv.getInt32(at, true)},${dv.getInt32(at + 4, true)},${dv.getInt32(at + 8, true)}`;
    const nv = dv.getUint32(at + 12, true), nt = dv.getUint32(at + 16, true), wide = nv > 0xffff;
    const size = BLOCK_HEAD + 15 * nv + 3 * nt * (wide ? 4 : 2);
    const bytes = body.slice(at, at + size);
    const copy = (off, len) => bytes.buffer.slice(bytes.byteOffset + off, bytes.byteOffset + off + len);
    const geo = new THREE.BufferGeometry();
    geo.setAttribute("position", new THREE.BufferAttribute(new Float32Array(copy(BLOCK_HEAD, 12 * nv)), 3));
    geo.setAttribute("color", new THREE.BufferAttribute(new Uint8Array(copy(BLOCK_HEAD + 12 * nv, 3 * nv)), 3, true));
    const idx = copy(BLOCK_HEAD + 15 * nv, 3 * nt * (wide ? 4 : 2));
    geo.setIndex(new THREE.BufferAttribute(wide ? new Uint32Array(idx) : new Uint16Array(idx), 1));
    geo.computeVertexNormals();
    drop(key);
    const mesh = new THREE.Mesh(geo, material);
    blocks.set(key, { bytes, mesh });
    group.add(mesh);
    at += size;
  }
  for (let k = 0; k < nRem; k++, at += 12) drop(`${dv.getInt32(at, true)},${dv.getInt32(at + 4, true)},${dv.getInt32(at + 8, true)}`);
  return { version, base };
}

async function gunzip(bytes) {
  const s = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
  return new Uint8Array(await new Response(s).arrayBuffer());
}

// SPZ v2 body -> interleaved records (the same [N, record] rows as mapper/gaussians/_spz.py quantise)
async function spzRecords(spz) {
  const raw = await gunzip(spz);
  const dv = new DataView(raw.buffer, raw.byteOffset, raw.byteLength);
  if (dv.getUint32(0, true) !== 0x5053474e || dv.getUint32(4, true) !== 2) throw new Error("not an SPZ v2 file");
  const n = dv.getUint32(8, true), degree = raw[12], fb = raw[13];
  const rec = 19 + 3 * ((degree + 1) ** 2 - 1);
  const out = new Uint8Array(n * rec);
  let at = 16;
  for (const [a, b] of [[0, 9], [9, 10], [10, 13], [13, 16], [16, 19], [19, rec]]) {
    const w = b - a;
    for (let i = 0; i < n; i++) for (let k = 0; k < w; k++) out[i * rec + a + k] = raw[at + i * w + k];
    at += n * w;
  }
  return { n, rec, fb, records: out };
}

// one quantised record -> what Spark's setSplat takes
function dequantise(r, fb, o) {
  const s = 1 / (1 << fb);
  for (let c = 0; c < 3; c++) {
    let f = r[3 * c] | (r[3 * c + 1] << 8) | (r[3 * c + 2] << 16);
    if (f & 0x800000) f -= 1 << 24;
    o.center.setComponent(c, f * s);
  }
  o.opacity = r[9] / 255;
  o.color.setRGB(...[10, 11, 12].map((k) => Math.min(1, Math.max(0, 0.5 + SH_C0 * ((r[k] / 255 - 0.5) / 0.15)))));
  o.scales.set(Math.exp(r[13] / 16 - 10), Math.exp(r[14] / 16 - 10), Math.exp(r[15] / 16 - 10));
  const x = r[16] / 127.5 - 1, y = r[17] / 127.5 - 1, z = r[18] / 127.5 - 1;
  o.quat.set(x, y, z, Math.sqrt(Math.max(0, 1 - x * x - y * y - z * z)));
  return o;
}

export class SceneStream {
  constructor({ url, token, onMesh, onChange, onState }) {
    Object.assign(this, { url, token, onMesh, onChange: onChange || (() => {}), onState: onState || (() => {}) });
    this.group = new THREE.Group();
    this.meshGroup = new THREE.Group();  // the TSDF mesh, one THREE.Mesh per TSDF block
    this.meshBlocks = new Map();
    this.meshMaterial = new THREE.MeshStandardMaterial({ vertexColors: true, roughness: 0.9 });
    this.meshVersion = null;
    this.resident = new Map();  // id -> { rec: Uint8Array, inst, index }
    this.byIndex = [];  // Spark index -> id (or -1 when free)
    this.free = [];
    this.highlights = new Set();
    this.version = null;
    this.seq = 0;
    this.lagMs = null;
    this.awaitingSnapshot = true;
    this.stats = { frames: 0, bytes: 0, snapshots: 0, deltas: 0, meshes: 0, gaps: 0, resyncs: 0, dropped: 0 };
    this.dropRate = 0;  // tests: the fraction of delta frames "lost in transit"
    this._rng = 12345;
    this._tmp = { center: new THREE.Vector3(), scales: new THREE.Vector3(), quat: new THREE.Quaternion(), color: new THREE.Color(), opacity: 0 };
    this._chain = Promise.resolve();
    this._resyncAt = Date.now();  // the first snapshot is asked for by connecting
  }

  connect() {
    const ws = new WebSocket(this.url);
    ws.binaryType = "arraybuffer";
    this.ws = ws;
    ws.onopen = () => ws.send(JSON.stringify({ type: "auth", token: this.token }));
    ws.onmessage = (e) => {
      if (typeof e.data === "string") { this._text(JSON.parse(e.data)); return; }
      // frames are applied strictly in order (a snapshot's SPZ load is asynchronous)
      this._chain = this._chain.then(() => this._frame(e.data)).catch((err) => this.onState("error", err));
    };
    ws.onclose = (e) => { this.closed = { code: e.code, reason: e.reason }; this.onState("closed", this.closed); };
    return this;
  }

  close() { this.ws?.close(); }

  // the operator's head in the map frame (metres): a server whose map exceeds what a client keeps chooses
  // the resident set by it (nearest and most visible first) and sends the drops and adds as it moves
  setPose(x, y, z) {
    const now = Date.now(), last = this._pose;
    if (!this.ws || this.ws.readyState !== WebSocket.OPEN || now - (this._poseAt || 0) < POSE_MS) return;
    if (last && Math.hypot(x - last[0], y - last[1], z - last[2]) < POSE_STEP_M) return;
    this._pose = [x, y, z];
    this._poseAt = now;
    this.ws.send(JSON.stringify({ type: "pose", position: this._pose }));
  }

  _text(msg) {
    if (msg.type === "hello") this.onState("open", msg);
    else if (msg.type === "stats") this.serverStats = msg;
    else if (msg.type === "tick" && msg.seq > this.seq && !this.awaitingSnapshot) {  // the newest frames were lost
      this._chain = this._chain.then(() => { if (msg.seq > this.seq && !this.awaitingSnapshot) { this.stats.gaps += 1; this.resync(); } });
    } else if (msg.type === "tick" && this.awaitingSnapshot && Date.now() - this._resyncAt > RESYNC_RETRY_MS) {
      // still waiting for a snapshot a tick later: the request was coalesced away by the server's rate
      // limit or the snapshot failed to load; ask again (otherwise the client would wait forever)
      this._chain = this._chain.then(() => { if (this.awaitingSnapshot && Date.now() - this._resyncAt > RESYNC_RETRY_MS) this.resync(); });
    }
  }

  _random() {  // a small LCG, so a test's drops are reproducible
    this._rng = (Math.imul(this._rng, 1664525) + 1013904223) >>> 0;
    return this._rng / 2 ** 32;
  }

  resync() {
    this.awaitingSnapshot = true;
    this._resyncAt = Date.now();
    this.stats.resyncs += 1;
    this.ws.send(JSON.stringify({ type: "resync" }));
  }

  async _frame(buf) {
    const dv = new DataView(buf);
    const kind = dv.getUint8(0), seq = dv.getUint32(4, true), frameVersion = dv.getUint32(8, true), published = dv.getFloat64(12, true);
    if (kind === KIND.DELTA && this.dropRate > 0 && this._random() < this.dropRate) { this.stats.dropped += 1; return; }
    this.stats.frames += 1;
    this.stats.bytes += buf.byteLength;
    const gap = seq !== this.seq + 1;
    this.seq = seq;
    const body = new Uint8Array(buf, FRAME_BYTES);
    if (kind === KIND.MESH) {
      const { base } = applyMeshBlocks(body, this.meshBlocks, this.meshGroup, this.meshMaterial);
      this.stats.meshes += 1;
      this.stats.meshBlocksBase = base;
      this.meshVersion = frameVersion;
      this.onMesh?.(this.meshGroup, frameVersion);
      return;
    }
    if (gap && kind !== KIND.SNAPSHOT) {
      this.stats.gaps += 1;
      if (!this.awaitingSnapshot) this.resync();
      return;
    }
    if (kind === KIND.SNAPSHOT) await this._snapshot(body);
    else if (kind === KIND.DELTA && !this.awaitingSnapshot) this._delta(body);
    else return;
    this.lagMs = Date.now() - published * 1000;
    this.onChange();
  }

  async _snapshot(body) {
    const dv = new DataView(body.buffer, body.byteOffset, body.byteLength);
    const version = dv.getUint32(4, true), n = dv.getUint32(8, true), spzBytes = dv.getUint32(12, true);
    const spz = body.slice(SPLATS_HEADER, SPLATS_HEADER + spzBytes);
    const { records, rec, fb } = await spzRecords(spz);
    const at = SPLATS_HEADER + spzBytes;
    const idView = new DataView(body.buffer, body.byteOffset + at, 8 * n);
    // Spark decodes the .spz itself: the file is what any SPZ viewer would load
    const packed = new PackedSplats({ fileBytes: spz, fileType: "spz", maxSplats: Math.max(1024, Math.ceil(n * 1.25)) });
    await packed.initialized;
    const mesh = new SplatMesh({ packedSplats: packed });
    await mesh.initialized;
    for (const old of [...this.group.children]) { this.group.remove(old); old.dispose?.(); }
    this.group.add(mesh);
    Object.assign(this, { packed, mesh, rec, fb, version, resident: new Map(), byIndex: new Array(n), free: [] });
    for (let i = 0; i < n; i++) {
      const id = idView.getUint32(4 * i, true), inst = idView.getInt32(4 * n + 4 * i, true);
      this.resident.set(id, { rec: records.slice(i * rec, (i + 1) * rec), inst, index: i });
      this.byIndex[i] = id;
    }
    this.awaitingSnapshot = false;
    this.stats.snapshots += 1;
    if (this.highlights.size) this._recolourAll();
  }

  _delta(body) {
    const dv = new DataView(body.buffer, body.byteOffset, body.byteLength);
    const version = dv.getUint32(4, true), base = dv.getUint32(8, true);
    const nAdd = dv.getUint32(12, true), nChg = dv.getUint32(16, true), nRem = dv.getUint32(20, true), nLab = dv.getUint32(24, true);
    const rec = dv.getUint16(28, true);
    if (base !== this.version || rec !== this.rec) { this.resync(); return; }
    let at = DELTA_HEADER;
    for (let k = 0; k < nAdd + nChg; k++) {
      const id = dv.getUint32(at, true);
      const r = body.slice(at + 4, at + 4 + rec);
      at += 4 + rec;
      let e = this.resident.get(id);
      if (!e) {
        e = { rec: r, inst: -1, index: this.free.length ? this.free.pop() : this.byIndex.length };
        this.resident.set(id, e);
        this.byIndex[e.index] = id;
        if (e.index >= this.packed.numSplats) { this._put(e, true); continue; }
      }
      e.rec = r;
      this._put(e);
    }
    for (let k = 0; k < nRem; k++, at += 4) {
      const id = dv.getUint32(at, true), e = this.resident.get(id);
      if (!e) continue;
      const t = this._tmp;
      t.center.set(0, 0, 0); t.scales.set(0, 0, 0); t.quat.set(0, 0, 0, 1);
      this.packed.setSplat(e.index, t.center, t.scales, t.quat, 0, t.color);
      this.resident.delete(id);
      this.byIndex[e.index] = -1;
      this.free.push(e.index);
    }
    for (let k = 0; k < nLab; k++, at += 8) {
      const e = this.resident.get(dv.getUint32(at, true));
      if (!e) continue;
      const lit = this.highlights.has(e.inst);
      e.inst = dv.getInt32(at + 4, true);
      if (lit !== this.highlights.has(e.inst)) this._put(e);
    }
    this.version = version;
    this.stats.deltas += 1;
    this.packed.needsUpdate = true;
    this.mesh.updateGenerator();
  }

  _put(e, push = false) {
    const t = dequantise(e.rec, this.fb, this._tmp);
    let opacity = t.opacity;
    if (this.highlights.has(e.inst)) { t.color.lerp(HIGHLIGHT, 0.75); opacity = Math.max(opacity, 0.8); }
    if (push) this.packed.pushSplat(t.center, t.scales, t.quat, opacity, t.color);
    else this.packed.setSplat(e.index, t.center, t.scales, t.quat, opacity, t.color);
  }

  _recolourAll() {
    for (const e of this.resident.values()) this._put(e);
    this.packed.needsUpdate = true;
    this.mesh.updateGenerator();
  }

  // light the Gaussians of these objects (ids of the Scene Model's objects)
  setHighlights(ids) {
    const next = new Set(ids);
    if (next.size === this.highlights.size && [...next].every((i) => this.highlights.has(i))) return;
    const changed = new Set([...next, ...this.highlights].filter((i) => next.has(i) !== this.highlights.has(i)));
    this.highlights = next;
    if (!this.packed) return;
    for (const e of this.resident.values()) if (changed.has(e.inst)) this._put(e);
    this.packed.needsUpdate = true;
    this.mesh.updateGenerator();
    this.onChange();
  }

  litCount() {  // Gaussians Spark now draws in the highlight colour (tests)
    let n = 0;
    for (const e of this.resident.values()) {
      const c = this.packed.getSplat(e.index).color;
      if (Math.abs(c.r - 0.8) < 0.2 && c.b < 0.5 && this.highlights.has(e.inst)) n += 1;
    }
    return n;
  }

  // every triangle of the mesh blocks held, each as its corners (x, y, z, r, g, b) rotated to start at the
  // smallest, sorted (tests compare it with the server's mesh)
  meshTriangles() {
    const out = [];
    for (const { mesh } of this.meshBlocks.values()) {
      const p = mesh.geometry.getAttribute("position").array, c = mesh.geometry.getAttribute("color").array;
      const ix = mesh.geometry.getIndex().array;
      for (let t = 0; t < ix.length; t += 3) {
        const corners = [0, 1, 2].map((k) => { const i = ix[t + k]; return [p[3 * i], p[3 * i + 1], p[3 * i + 2], c[3 * i], c[3 * i + 1], c[3 * i + 2]]; });
        const less = (a, b) => { for (let k = 0; k < 6; k++) if (a[k] !== b[k]) return a[k] < b[k]; return false; };
        let m = 0;
        for (const k of [1, 2]) if (less(corners[k], corners[m])) m = k;
        out.push([...corners.slice(m), ...corners.slice(0, m)].flat());
      }
    }
    const cmp = (a, b) => { for (let k = 0; k < a.length; k++) if (a[k] !== b[k]) return a[k] - b[k]; return 0; };
    return out.sort(cmp);
  }

  // FNV-1a over the resident set sorted by id: id u32 LE, record, object id i32 LE (mapper checksum())
  checksum() {
    let h = 0x811c9dc5;
    const eat = (b) => { h = Math.imul(h ^ b, 0x01000193) >>> 0; };
    for (const id of [...this.resident.keys()].sort((a, b) => a - b)) {
      const e = this.resident.get(id);
      for (let k = 0; k < 4; k++) eat((id >>> (8 * k)) & 0xff);
      for (const b of e.rec) eat(b);
      for (let k = 0; k < 4; k++) eat((e.inst >>> (8 * k)) & 0xff);
    }
    return h >>> 0;
  }

  // what Spark holds: live (opacity > 0) splats, and the largest centre error against the records
  sparkCheck() {
    let live = 0, maxErr = 0;
    for (const e of this.resident.values()) {
      const s = this.packed.getSplat(e.index), t = dequantise(e.rec, this.fb, this._tmp);
      if (s.opacity > 0) live += 1;
      maxErr = Math.max(maxErr, s.center.distanceTo(t.center));
    }
    return { live, resident: this.resident.size, numSplats: this.packed.numSplats, maxCenterError: maxErr };
  }
}
