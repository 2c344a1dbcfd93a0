//! `exo top`: a live view of a running domain ([`exo_record::top`] computes it, ratatui draws
//! it). Several updates a second; fits an 80×24 terminal; `q`, Esc or Ctrl-C quits and
//! restores the terminal. Without a terminal on standard output it prints one text snapshot
//! after `--seconds` (for scripts and logs).

use super::{Outcome, SUCCESS, usage};
use crate::cli::{Cli, TopArgs};
use exo_record::top::{Snapshot, Top};
use exo_runtime::{clock, signals};
use exo_types::MonoTime;
use std::io::IsTerminal as _;

/// How often the screen is redrawn, ns.
const DRAW_EVERY_NS: u64 = 250_000_000;
/// How often the subscribers are drained, ns.
const DRAIN_EVERY_NS: u64 = 10_000_000;

/// `exo top`.
pub fn execute(cli: &Cli, a: &TopArgs) -> anyhow::Result<Outcome> {
    let Some(domain) = cli.domain.clone() else {
        return Err(usage(
            "exo top needs --domain (the one `exo run` prints at start)",
        ));
    };
    if !(a.seconds.is_finite() && a.seconds > 0.0) {
        return Err(usage(format!("--seconds {} (must be > 0)", a.seconds)));
    }
    let profile = super::record::profile_of(cli, a.profile)?;
    // The devices as the running chain has them.
    let devices = super::record::devices_of(cli, &domain)?;
    let stages: Vec<exo_types::Stage> = exo_types::topology::chain_of(profile, devices)
        .stages
        .iter()
        .map(|s| s.stage)
        .collect();
    let mut top = Top::new(&stages);
    signals::install();
    let watch = exo_record::live::Watch::open(&domain, profile, devices)?;
    if !std::io::stdout().is_terminal() {
        let until = clock::now().plus_secs(a.seconds);
        let mut next = clock::now();
        while clock::now() < until && !signals::requested() {
            next = MonoTime(next.0 + DRAIN_EVERY_NS);
            clock::sleep_until(next);
            watch.drain(&mut top);
        }
        print!("{}", exo_record::top::text(&top.snapshot(clock::now().0)));
        return Ok(SUCCESS);
    }
    let mut terminal = ratatui::try_init()?;
    let r = ui(&mut terminal, &watch, &mut top, &domain, profile.name());
    ratatui::restore();
    r?;
    Ok(SUCCESS)
}

fn ui(
    terminal: &mut ratatui::DefaultTerminal,
    watch: &exo_record::live::Watch,
    top: &mut Top,
    domain: &str,
    profile: &str,
) -> anyhow::Result<()> {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind, KeyModifiers};
    let mut next_drain = clock::now();
    let mut next_draw = clock::now();
    loop {
        let now = clock::now();
        if now >= next_draw {
            let snap = top.snapshot(now.0);
            terminal.draw(|f| draw(f, &snap, domain, profile))?;
            next_draw = MonoTime(next_draw.0 + DRAW_EVERY_NS).max(now);
        }
        // Wait for a key until the next drain (an event-driven wait with a deadline).
        next_drain = MonoTime(next_drain.0 + DRAIN_EVERY_NS).max(now);
        let wait = core::time::Duration::from_nanos(next_drain.0.saturating_sub(clock::now().0));
        if event::poll(wait)?
            && let Event::Key(k) = event::read()?
            && k.kind == KeyEventKind::Press
        {
            let ctrl_c =
                k.code == KeyCode::Char('c') && k.modifiers.contains(KeyModifiers::CONTROL);
            if matches!(k.code, KeyCode::Char('q') | KeyCode::Esc) || ctrl_c {
                return Ok(());
            }
        }
        if signals::requested() {
            return Ok(());
        }
        watch.drain(top);
    }
}

fn draw(f: &mut ratatui::Frame, s: &Snapshot, domain: &str, profile: &str) {
    use ratatui::layout::{Constraint, Layout};
    use ratatui::style::{Modifier, Style};
    use ratatui::widgets::{Block, Paragraph, Row, Table};
    let [head, table, foot] = Layout::vertical([
        Constraint::Length(1),
        Constraint::Length(s.stages.len() as u16 + 3),
        Constraint::Min(4),
    ])
    .areas(f.area());
    f.render_widget(
        Paragraph::new(format!(
            "exo top: domain {domain}, {profile}; {:.0} messages/s   (q quits)",
            s.messages_per_s
        )),
        head,
    );
    let rows = s.stages.iter().map(|r| {
        let note = match r.silent_s {
            None => "not heard".to_string(),
            Some(t) if r.exited => format!("exited {t:.0} s"),
            Some(t) if t > 1.0 => format!("silent {t:.1} s"),
            Some(_) => r.mode.clone(),
        };
        Row::new(vec![
            r.stage.to_string(),
            r.pid.to_string(),
            format!("{:.1}", r.rate_hz),
            format!("{:.0}", r.max_work_us),
            r.misses.to_string(),
            r.late.to_string(),
            r.stale.to_string(),
            r.rejected.to_string(),
            r.restarts.to_string(),
            note,
        ])
    });
    let widths = [
        Constraint::Length(11),
        Constraint::Length(7),
        Constraint::Length(8),
        Constraint::Length(7),
        Constraint::Length(6),
        Constraint::Length(5),
        Constraint::Length(5),
        Constraint::Length(5),
        Constraint::Length(3),
        Constraint::Min(8),
    ];
    let header = Row::new(vec![
        "stage", "pid", "rate Hz", "max µs", "misses", "late", "stale", "rej", "rs", "mode",
    ])
    .style(Style::default().add_modifier(Modifier::BOLD));
    f.render_widget(
        Table::new(rows, widths)
            .header(header)
            .block(Block::bordered().title(" stages ")),
        table,
    );
    let mut lines: Vec<String> = s
        .hops
        .iter()
        .map(|h| {
            format!(
                "{:<26} p50 {:>5.0}  p99 {:>5.0}  max {:>6.0} µs  budget {:.0}",
                h.name, h.p50_us, h.p99_us, h.max_us, h.budget_us
            )
        })
        .collect();
    lines.push(format!(
        "joint {}   drives {}   exercise {}",
        if s.joint_mode.is_empty() {
            "—"
        } else {
            &s.joint_mode
        },
        s.drives,
        s.exercise_s.map_or("—".into(), |t| format!("{t:.1} s"))
    ));
    f.render_widget(
        Paragraph::new(lines.join("\n")).block(Block::bordered().title(" chain ")),
        foot,
    );
}
