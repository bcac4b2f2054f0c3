// Remote stereo: the host renders both eyes from the head pose this page sends and streams them over a
// WebRTC data channel as JPEG chunks (POST /v1/webrtc/offer; layouts in server/streaming/_webrtc.py).
// Non-trickle ICE: the offer goes out once gathering is complete; iceServers [] (a LAN, no STUN/TURN).
const CHUNK_BYTES = 12;  // frame u32, pose u32, eye u8, chunk u8, chunks u8, reserved u8

export class RemoteStereo {
  // session: the agent session whose highlights and proposals the host draws; quality(): colour by quality
  constructor({ api, canvases, onState, session, quality }) {
    Object.assign(this, { api, canvases, session, quality: quality || (() => false), onState: onState || (() => {}) });
    this.poseId = 0;
    this.sentAt = new Map();  // pose id -> performance.now() when sent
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
    if (this.sentAt.size > 256) this.sentAt.delete(this.sentAt.keys().next().value);
    this.ctl.send(JSON.stringify({ type: "pose", id, t, eyes, quality: Boolean(this.quality()) }));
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
    this.frames[eye] += 1;
    const sent = this.sentAt.get(pose);
    if (sent != null && eye === 1) this.latencies.push(performance.now() - sent);
  }
}
