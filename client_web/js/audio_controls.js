// The sound's controls (docs/client.md, "Sound"): the toolbar's mute button and volume slider, the overlay's
// "sound" row (its state, and each ear's level), and the first click or key that lets the browser start it.

/** Wire `audio` (a SpatialAudio) to the page's controls; returns a function that refreshes the overlay row. */
export function wireAudioControls(audio) {
  const $ = (id) => document.getElementById(id);
  const mute = $("mute");
  const volume = $("volume");
  const row = $("s-sound");
  const status = $("status");
  const unlock = () => audio.resume().then(refresh);
  // autoplay rules: an AudioContext starts only in a user gesture (the first click or key, or Enter XR)
  window.addEventListener("pointerdown", unlock, { capture: true });
  window.addEventListener("keydown", unlock, { capture: true });
  mute.addEventListener("click", () => {
    audio.setMuted(!audio.muted);
    refresh();
  });
  volume.addEventListener("input", () => audio.setVolume(Number(volume.value) / 100));

  function refresh() {
    const state = audio.state;
    mute.hidden = volume.hidden = state === "none";
    mute.textContent = audio.muted ? "Unmute" : "Mute";
    mute.setAttribute("aria-pressed", String(audio.muted));
    let text = {
      none: "none in this content",
      waiting: "waiting for the track",
      blocked: "blocked by the browser: click or press a key to start it",
      muted: "muted",
      playing: "playing",
    }[state];
    if (state === "playing" || state === "muted") {
      const [l, r] = audio.levels();
      if (l !== null) text += ` · L ${(20 * Math.log10(l + 1e-6)).toFixed(0)} / R ${(20 * Math.log10(r + 1e-6)).toFixed(0)} dBFS`;
    }
    if (audio.blockedReason) text += ` (${audio.blockedReason})`;
    row.textContent = text;
    status.dataset.sound = state; // styles and tests may read it
    return state;
  }
  setInterval(refresh, 250);
  return refresh;
}
