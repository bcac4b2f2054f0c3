// Remote stereo: the host renders both eyes from the head pose this page sends and streams them over a
// WebRTC data channel as JPEG chunks (POST /v1/webrtc/offer; layouts in server/streaming/_webrtc.py).
// Non-trickle ICE: the offer goes out once gathering is complete; iceServers [] (a LAN, no STUN/TURN).
const CHUNK_BYTES = 12;  // frame u32, pose u32, eye u8, chunk u8, chunks u8, reserved u8

// Late-frame reprojection (server/streaming/_reproject.py is the same math): the affine that maps a frame
// rendered from `frameM` to the view from `nowM` (camera -> map, column-major, GL axes) by their rotation,
// the homography K R K^-1 linearised at the image centre; canvas setTransform(a, b, c, d, e, f) order.
export function warpAffine(frameM, nowM, f, w, h) {
  const R = (m) => [[m[0], -m[4], -m[8]], [m[1], -m[5], -m[9]], [m[2], -m[6], -m[10]]];  // OpenCV axes
  const Rf = R(frameM), Rn = R(nowM);
  const N = [0, 1, 2].map((i) => [0, 1, 2].map((j) => Rn[0][i] * Rf[0][j] + Rn[1][i] * Rf[1][j] + Rn[2][i] * Rf[2][j]));
  const cx = (w - 1) / 2, cy = (h - 1) / 2;
  const toNow = (u, v) => {
    const x = (u - cx) / f, y = (v - cy) / f;
    const d = N.map((r) => r[0] * x + r[1] * y + r[2]);
    return [cx + f * d[0] / d[2], cy + f * d[1] / d[2]];
  };
  const o = toNow(cx, cy), ex = toNow(cx + 1, cy), ey = toNow(cx, cy + 1);
  const a = ex[0] - o[0], b = ex[1] - o[1], c = ey[0] - o[0], d = ey[1] - o[1];
  return [a, b, c, d, o[0] - a * cx - c * cy, o[1] - b * cx - d * cy];
}

export class RemoteStereo {
  // session: the agent session whose highlights and proposals the host draws; quality(): colour by quality
  constructor({ api, canvases, onState, session, quality }) {
    Object.assign(this, { api, canvases, session, quality: quality || (() => false), onState: onState || (() => {}) });
    this.poseId = 0;
    this.sentAt = new Map();  // pose id -> performance.now() when sent
    this.sentEyes = new Map();  // pose id -> the eyes sent (for reprojection)
    this.shown = [null, null];  // per eye: { img, pose } of the newest frame drawn
    this.reprojected = 0;  // redraws of a late frame warped to the current head pose
    this.parts = new Map();  // `${frame}:${eye}` -> { chunks: [], got, pose }
    this.frames = [0, 0];
    this.lastPose = [-1, -1];
    this.latencies = [];
    this.hostRenderMs = [];
    this.errors = [];
  }

  async start(iceServers = []) {
    const pc = new RTCPeerConnection({ iceServers });
    this.pc = pc;
    this.ctl = pc.createDataChannel("ctl");
    this.data = pc.createDataChannel("frames", { ordered: false, maxRetransmits: 0 });
    this.data.binaryType = "arraybuffer";
    this.received = 0;
    this.data.onmessage = (e) => { this.received += 1; this._chunk(e.data).catch((err) => this.errors.push(String(err))); };
    this.ctl.onmessage = (e) => {
      this.received += 1;
      const m = JSON.parse(e.data);
      if (m.type === "frame") this.hostRenderMs.push(m.render_ms);
      else if (m.type === "error") this.errors.push(m.message);
    };
    const opened = new Promise((resolve) => { this.ctl.onopen = resolve; });
    await pc.setLocalDescription(await pc.createOffer());
    if (pc.iceGatheringState !== "complete") {
      await new Promise((resolve) => pc.addEventListener("icegatheringstatechange", () => { if (pc.iceGatheringState === "complete") resolve(); }));
    }
    const answer = await this.api.json("/v1/webrtc/offer", { method: "POST", body: JSON.stringify({ sdp: pc.localDescription.sdp, type: "offer", ...(this.session ? { session_id: this.session } : {}) }) });
    await pc.setRemoteDescription(answer);
    await opened;
    this.onState("open");
    return this;
  }

  stop() { this.pc?.close(); this.pc = null; }

  // eyes: [{ matrix: 16 numbers (camera -> map, column-major), fov_y_deg }, ...] left then right
  sendPose(eyes) {
    if (!this.ctl || this.ctl.readyState !== "open") return;
    const id = ++this.poseId, t = performance.now();
    this.sentAt.set(id, t);
    this.sentEyes.set(id, eyes);
    if (this.sentAt.size > 256) this.sentAt.delete(this.sentAt.keys().next().value);
    if (this.sentEyes.size > 256) this.sentEyes.delete(this.sentEyes.keys().next().value);
    this.ctl.send(JSON.stringify({ type: "pose", id, t, eyes, quality: Boolean(this.quality()) }));
  }

  // Each display frame: a frame rendered from an older pose than `eyesNow` is redrawn warped by the
  // rotation between the two (translation ignored), so a late frame still follows the head.
  reproject(eyesNow) {
    for (const eye of [0, 1]) {
      const s = this.shown[eye], then = s && this.sentEyes.get(s.pose);
      if (!then || !eyesNow[eye]) continue;
      const c = this.canvases[eye], w = c.width, h = c.height;
      const f = 0.5 * h / Math.tan((then[eye].fov_y_deg * Math.PI / 180) / 2);
      const A = warpAffine(then[eye].matrix, eyesNow[eye].matrix, f, w, h);
      if (Math.abs(A[4]) + Math.abs(A[5]) < 0.25 && Math.abs(A[1]) + Math.abs(A[2]) < 1e-3) continue;  // on time
      const g = c.getContext("2d");
      g.setTransform(1, 0, 0, 1, 0, 0);
      g.fillStyle = "#000";
      g.fillRect(0, 0, w, h);
      g.setTransform(...A);
      g.drawImage(s.img, 0, 0);
      g.setTransform(1, 0, 0, 1, 0, 0);
      this.reprojected += 1;
    }
  }

  async _chunk(buf) {
    const dv = new DataView(buf);
    const frame = dv.getUint32(0, true), pose = dv.getUint32(4, true), eye = dv.getUint8(8), k = dv.getUint8(9), n = dv.getUint8(10);
    const key = `${frame}:${eye}`;
    let p = this.parts.get(key);
    if (!p) { p = { chunks: new Array(n), got: 0, pose }; this.parts.set(key, p); }
    if (!p.chunks[k]) { p.chunks[k] = new Uint8Array(buf, CHUNK_BYTES); p.got += 1; }
    if (p.got < n) return;
    this.parts.delete(key);
    for (const old of this.parts.keys()) if (Number(old.split(":")[0]) < frame - 4) this.parts.delete(old);  // lost chunks
    if (pose < this.lastPose[eye]) return;  // an older frame overtook by a newer one
    this.lastPose[eye] = pose;
    const img = await createImageBitmap(new Blob(p.chunks, { type: "image/jpeg" }));
    const c = this.canvases[eye];
    c.width = img.width; c.height = img.height;
    c.getContext("2d").drawImage(img, 0, 0);
    this.shown[eye]?.img.close?.();
    this.shown[eye] = { img, pose };
    this.frames[eye] += 1;
    const sent = this.sentAt.get(pose);
    if (sent != null && eye === 1) this.latencies.push(performance.now() - sent);
  }
}
