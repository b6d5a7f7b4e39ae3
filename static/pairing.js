// Pairing token: taken once from #token= in the printed link (a fragment never reaches a server
// or its logs; ?token= is accepted too), then kept in localStorage.

const STORAGE_KEY = "wheelarm.token";

function safeStorage() {
  try {
    return window.localStorage;
  } catch {
    return null; // storage disabled (private mode): the token lives only in this page
  }
}

/** The token in a link's fragment (#token=…) or query (?token=…), else null. */
function tokenInUrl(url) {
  const fragment = new URLSearchParams(url.hash.replace(/^#/, ""));
  return fragment.get("token") || url.searchParams.get("token");
}

/** Token from the address bar (stored, then removed from the URL) or from storage. */
export function takeToken() {
  const url = new URL(window.location.href);
  const fromUrl = tokenInUrl(url);
  const storage = safeStorage();
  if (fromUrl) {
    storage?.setItem(STORAGE_KEY, fromUrl);
    url.searchParams.delete("token");
    // The token must not stay visible (shoulder surfing, screenshots, shared links).
    window.history.replaceState(null, "", url.pathname + url.search);
    return fromUrl;
  }
  return storage?.getItem(STORAGE_KEY) || null;
}

/** Forget a token the server rejected, so a fresh link can pair the phone again. */
export function forgetToken() {
  safeStorage()?.removeItem(STORAGE_KEY);
}

/** Token from a pasted link or a bare token string; null when there is none. */
export function tokenFromText(text) {
  const trimmed = text.trim();
  if (!trimmed) return null;
  try {
    const token = tokenInUrl(new URL(trimmed));
    if (token) return token;
  } catch {
    // not a URL: maybe the bare token
  }
  return /^[A-Za-z0-9_\-.~]{4,}$/.test(trimmed) ? trimmed : null;
}

/** Store a token chosen on the pairing screen. */
export function storeToken(token) {
  safeStorage()?.setItem(STORAGE_KEY, token);
}
