// Play mode: follow a board the person plays here. Click a peg, then a hole; the gateway turns the click into an
// observation of the followed game (POST /api/games/{id}/observe), the solver infers the move, and the avatar
// mirrors it. The panel shows the solver's analysis live (its own WebSocket, the analysis channel only).
const decode = globalThis.MessagePack.decode;
const $ = (id) => document.getElementById(id);

const play = {
  gameId: null, analysis: null, selected: null, hint: false, socket: null, refused: null, sent: 0,
};

function holes() { return [...$('play-board').querySelectorAll('.cell')]; }

function render() {
  const a = play.analysis;
  const occupied = new Set(a ? a.cells : []);
  const hint = play.hint && a && a.hint ? a.hint : null;
  for (const el of holes()) {
    const c = Number(el.dataset.cell);
    el.classList.toggle('peg', occupied.has(c));
    el.classList.toggle('selected', play.selected === c);
    el.classList.toggle('hint-from', !!hint && hint.from_cell === c);
    el.classList.toggle('hint-to', !!hint && hint.to_cell === c);
  }
  $('play-pegs').textContent = a ? String(a.pegs) : '–';
  $('play-best').textContent = a ? (a.best_score ?? 'unknown') : '–';
  $('play-centre').textContent = a ? (a.centre_finish === null ? 'unknown' : a.centre_finish ? 'yes' : 'no') : '–';
  $('play-moves').textContent = a ? String(a.moves_played) : '–';
  let note = '';
  if (a && a.anomaly) note = `${a.anomaly}${a.differs.length ? ` (cells ${a.differs.join(', ')})` : ''}`;
  if (a && !a.hint && a.best_score !== null) note = note || 'no move left: the game is over';
  $('play-anomaly').textContent = note;
  $('play-hint-text').textContent = hint ? `${hint.from_cell} → ${hint.to_cell} (over ${hint.over_cell})` : '';
}

function listen(gameId) {
  if (play.socket) { play.socket.onclose = null; play.socket.close(); }
  Object.assign(play, { gameId, analysis: null, selected: null, hint: false, refused: null });
  $('play-panel').hidden = false;
  const proto = location.protocol === 'https:' ? 'wss' : 'ws';
  const ws = new WebSocket(`${proto}://${location.host}/ws/games/${encodeURIComponent(gameId)}?channels=analysis`);
  ws.binaryType = 'arraybuffer';
  ws.onmessage = (ev) => {
    const msg = decode(new Uint8Array(ev.data));
    if (msg.type === 'pegtwin.board_analysis' && msg.game_id === play.gameId) {
      if (!play.analysis || msg.seq >= play.analysis.seq) play.analysis = msg;
      render();
    }
  };
  play.socket = ws;
  render();
}

async function observe(body) {
  const resp = await fetch(`/api/games/${encodeURIComponent(play.gameId)}/observe`, {
    method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
  const data = await resp.json().catch(() => ({}));
  if (resp.status !== 202) {
    play.refused = data.error || `refused (${resp.status})`;
    $('play-refused').textContent = play.refused;
    return false;
  }
  play.sent++;
  play.refused = null;
  $('play-refused').textContent = '';
  return true;
}

async function click(cell) {
  const a = play.analysis;
  if (!a) return;
  if (play.selected === null || a.cells.includes(cell) && play.selected !== cell) {
    if (!a.cells.includes(cell)) {
      play.refused = `cell ${cell} has no peg: click a peg first, then the hole it jumps to`;
      $('play-refused').textContent = play.refused;
      return;
    }
    play.selected = cell; // a peg: the move starts here (another peg changes the choice)
    render();
    return;
  }
  if (play.selected === cell) { play.selected = null; render(); return; }
  const from = play.selected;
  play.selected = null;
  play.hint = false;
  render();
  await observe({ move: { from_cell: from, to_cell: cell } });
}

async function startFollowing() {
  const gameId = await window.pegtwin.requestGame({ follow: true, realtime: $('realtime').checked });
  if (gameId) listen(gameId);
}

function buildBoard(layout) {
  const el = $('play-board');
  el.innerHTML = '';
  el.style.gridTemplateColumns = `repeat(${layout.cols}, 1fr)`;
  const cells = new Set(layout.cells);
  for (let c = 0; c < layout.rows * layout.cols; c++) {
    const d = document.createElement('div');
    if (cells.has(c)) {
      d.className = 'cell';
      d.dataset.cell = String(c);
      d.title = `cell ${c}`;
      d.addEventListener('click', () => click(c));
    } else {
      d.className = 'off';
    }
    el.appendChild(d);
  }
}

async function init() {
  buildBoard(await (await fetch('/api/board')).json());
  $('follow').addEventListener('click', startFollowing);
  $('play-hint').addEventListener('click', () => { play.hint = !play.hint; render(); });
  // a followed game opened by its link (?game=...) is playable too, once its analysis comes
  const gameId = new URLSearchParams(location.search).get('game');
  if (gameId) listen(gameId);
}

window.pegtwinPlay = { play, listen, click, observe, startFollowing };
init();
