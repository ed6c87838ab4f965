// The server's API: requests with the access token, the errors they answer, and the one
// helper every operator command goes through.
import { $, say } from "./dom.js";

export const API = "/api";

// --- the access token -----------------------------------------------------------------------
// With COVCON_TOKEN set the console asks for it once and keeps it in this tab's session
// storage; it goes with every request (Authorization: Bearer) and, as a WebSocket cannot
// carry headers, with the stream as the subprotocol "bearer.<base64url(token)>".
const TOKEN_KEY = "covcon.token";
export const token = () => sessionStorage.getItem(TOKEN_KEY);
let asking = null;       // the open sign-in dialog's promise
let declined = false;    // the operator cancelled it: no asking again until "sign in"
export const hooks = {
  signedIn: () => {},    // a token was given (the stream may now open)
  unreachable: () => {}, // a request got no answer at all (the server is gone)
};

export function askToken(why) {
  if (!asking) {
    asking = new Promise((resolve) => {
      const dlg = $("auth-dlg");
      say("auth-msg", why);
      $("auth-token").value = "";
      const done = (t) => {
        dlg.close(); asking = null; declined = !t;
        $("auth-btn").hidden = !!t;
        if (t) { sessionStorage.setItem(TOKEN_KEY, t); hooks.signedIn(); }
        resolve(t);
      };
      $("auth-form").onsubmit = (ev) => { ev.preventDefault(); done($("auth-token").value.trim() || null); };
      $("auth-cancel").onclick = () => done(null);
      dlg.showModal();
    });
  }
  return asking;
}
$("auth-btn").addEventListener("click", () => { declined = false; askToken(""); });
export const mayAsk = () => !token() && !declined;

export function b64url(text) {
  const bytes = new TextEncoder().encode(text);
  return btoa(String.fromCharCode(...bytes)).replace(/\+/g, "-").replace(/\//g, "_").replace(/=+$/, "");
}

// An answer that is not 2xx: its status, and the server's reasons (a 422 names each field:
// "body.speed: speed must be in (0, 1000]"; a 409 / 503 says why in one sentence).
export class ApiError extends Error {
  constructor(status, statusText, detail) {
    const reasons = Array.isArray(detail)
      ? detail.map((e) => `${(e.loc || []).join(".")}: ${e.msg}`).join("; ")
      : (typeof detail === "string" && detail) || statusText;
    super(`${status} ${reasons}`);
    this.status = status;
    this.detail = detail;
  }
}

// `meta` (optional): its `headers` are set to the answer's (a page's X-Next-Since-Step, say)
export async function api(method, path, body, retried, meta) {
  const opts = { method, headers: {} };
  const t = token();
  if (t) opts.headers.authorization = `Bearer ${t}`;
  if (body !== undefined) {
    opts.headers["content-type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  let r;
  try { r = await fetch(API + path, opts); }
  catch (e) { hooks.unreachable(); throw new Error("the server does not answer"); }
  if (r.status === 401 && !retried && !declined) {  // ask (again), then try once more
    if (t) sessionStorage.removeItem(TOKEN_KEY);
    if (await askToken(t ? "that token was refused" : "")) return api(method, path, body, true, meta);
  }
  if (r.status === 401) $("auth-btn").hidden = false;
  if (meta) meta.headers = r.headers;
  const text = await r.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = text; }
  if (!r.ok) throw new ApiError(r.status, r.statusText, data && data.detail);
  return data;
}

// One operator command: send it, clear or show the error in the message line `msgId` (with
// the field and reason the server gives), then run `after` (a refresh) on success. Returns
// the answer, or undefined when it failed.
export async function command(msgId, method, path, body, after) {
  try {
    const out = await api(method, path, body);
    say(msgId, "");
    if (after) after(out);
    return out;
  } catch (e) {
    say(msgId, e.message);
    return undefined;
  }
}
