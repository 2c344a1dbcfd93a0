//! `exo synergy extract|train|evaluate`.

use crate::cli::{
    Cli, Format, SolverArg, SynergyCommand, SynergyEvaluateArgs, SynergyExtractArgs,
    SynergyTrainArgs,
};
use crate::imu::progress_bar;
use crate::synergy::{self as sy, Recording};
use anyhow::{Context, bail};
use exo_chain::config::ExoConfig;
use exo_models::learning::nmf::{self, Solver};
use exo_models::signal::emg::{self, ChainConfig};
use exo_plot::{Figure, PALETTE, Panel, Series};
use exo_synergy::model::SynergyModel;
use exo_synergy::train::{Progress, Settings};
use nalgebra::DMatrix;
use std::io::Write;
use std::path::Path;

/// Runs the subcommand.
pub fn execute(cli: &Cli, c: &SynergyCommand) -> anyhow::Result<()> {
    match c {
        SynergyCommand::Extract(a) => extract(a),
        SynergyCommand::Train(a) => train(cli, a),
        SynergyCommand::Evaluate(a) => evaluate(cli, a),
    }
}

/// The first second is the causal filters' settling (a DC offset at the start rings through
/// the band-pass): left out of the envelopes and the MVC peak.
const SETTLE_S: f64 = 1.0;

fn causal_envelopes(
    chain: &ChainConfig,
    fs: f64,
    channels: &[Vec<f64>],
) -> anyhow::Result<Vec<Vec<f64>>> {
    emg::envelopes(chain, fs, channels).map_err(|e| anyhow::anyhow!("EMG chain at {fs} Hz: {e}"))
}

fn peak_after_settling(env: &[Vec<f64>], fs: f64) -> Vec<f64> {
    let skip = (SETTLE_S * fs) as usize;
    env.iter()
        .map(|c| c.iter().skip(skip).fold(0.0f64, |m, v| m.max(*v)))
        .collect()
}

fn extract(a: &SynergyExtractArgs) -> anyhow::Result<()> {
    let rec = sy::read_emg_csv(&a.input)?;
    let fs = rec.sample_rate_hz;
    let chain = ChainConfig::default();
    if !(a.rate_hz >= 4.0 * chain.envelope_hz && a.rate_hz <= fs) {
        bail!(
            "--rate-hz {}: must be between {} Hz (4× the {} Hz envelope) and the EMG rate {fs} Hz",
            a.rate_hz,
            4.0 * chain.envelope_hz,
            chain.envelope_hz
        );
    }
    if !(a.vaf_threshold > 0.0 && a.vaf_threshold <= 1.0) {
        bail!("--vaf-threshold {}: must be in (0, 1]", a.vaf_threshold);
    }
    let m = rec.names.len();
    let k_max = a.k.unwrap_or(a.k_max.unwrap_or(m).min(8));
    if k_max == 0 || k_max > m.min(8) {
        bail!("k = {k_max}: must be 1..={} for {m} channels", m.min(8));
    }
    let env = causal_envelopes(&chain, fs, &rec.channels)?;
    let mvc = match &a.mvc {
        None => peak_after_settling(&env, fs),
        Some(p) => {
            let r = sy::read_emg_csv(p)?;
            if r.names != rec.names {
                bail!(
                    "{}: channels {:?} differ from the input's {:?}",
                    p.display(),
                    r.names,
                    rec.names
                );
            }
            peak_after_settling(
                &causal_envelopes(&chain, r.sample_rate_hz, &r.channels)?,
                r.sample_rate_hz,
            )
        }
    };
    if let Some(c) = mvc.iter().position(|v| !(*v > 0.0)) {
        bail!(
            "channel {} has no activity to normalise by (peak envelope 0)",
            rec.names[c]
        );
    }
    let step = ((fs / a.rate_hz).round() as usize).max(1);
    let skip = (SETTLE_S * fs) as usize;
    let idx: Vec<usize> = (skip..env[0].len()).step_by(step).collect();
    if idx.len() < 20 {
        bail!(
            "{}: too short after the {SETTLE_S} s settling ({} envelope frames)",
            a.input.display(),
            idx.len()
        );
    }
    let mat = DMatrix::from_fn(idx.len(), m, |r, c| (env[c][idx[r]] / mvc[c]).max(0.0));
    let base = nmf::Options {
        solver: match a.solver {
            SolverArg::Hals => Solver::Hals,
            SolverArg::Mu => Solver::Mu,
        },
        restarts: a.restarts.max(1),
        ..nmf::Options::new(1)
    };
    let ks: Vec<usize> = match a.k {
        Some(k) => vec![k],
        None => (1..=k_max).collect(),
    };
    let total = ks.len() * base.restarts * base.max_iter;
    let mut bar = progress_bar(format!("NMF {}", a.input.display()), total);
    let mut curve = Vec::new();
    for (i, k) in ks.iter().enumerate() {
        let fit = nmf::factorise(&mat, &nmf::Options { k: *k, ..base }, &mut |r, it| {
            bar((i * base.restarts + r) * base.max_iter + it)
        })?;
        curve.push(nmf::CurvePoint { k: *k, fit });
    }
    bar(total);
    eprintln!();
    let chosen = match a.k {
        Some(k) => k,
        None => nmf::choose_k(&curve, a.vaf_threshold).unwrap_or(1),
    };
    let fit = &curve.iter().find(|p| p.k == chosen).context("no fit")?.fit;
    std::fs::create_dir_all(&a.output)
        .with_context(|| format!("{}: cannot create", a.output.display()))?;
    let out = |name: &str| a.output.join(name);
    // envelopes.csv: exactly the matrix factorised.
    let mut w = std::io::BufWriter::new(std::fs::File::create(out("envelopes.csv"))?);
    writeln!(w, "{}", rec.names.join(","))?;
    for r in 0..mat.nrows() {
        let row: Vec<String> = (0..m).map(|c| mat[(r, c)].to_string()).collect();
        writeln!(w, "{}", row.join(","))?;
    }
    w.flush()?;
    let mut w = std::fs::File::create(out("vaf.csv"))?;
    writeln!(w, "k,vaf")?;
    for p in &curve {
        writeln!(w, "{},{}", p.k, p.fit.vaf)?;
    }
    let mut w = std::fs::File::create(out("synergies.csv"))?;
    writeln!(w, "synergy,{}", rec.names.join(","))?;
    for s in 0..chosen {
        let row: Vec<String> = (0..m).map(|c| fit.w[(s, c)].to_string()).collect();
        writeln!(w, "{},{}", s + 1, row.join(","))?;
    }
    let mut w = std::io::BufWriter::new(std::fs::File::create(out("activations.csv"))?);
    let names: Vec<String> = (1..=chosen).map(|s| format!("s{s}")).collect();
    writeln!(w, "t_s,{}", names.join(","))?;
    for (r, i) in idx.iter().enumerate() {
        let row: Vec<String> = (0..chosen).map(|s| fit.h[(r, s)].to_string()).collect();
        writeln!(w, "{},{}", *i as f64 / fs, row.join(","))?;
    }
    w.flush()?;
    // Per-muscle VAF of the chosen factorisation.
    let recon = &fit.h * &fit.w;
    let per_muscle: Vec<f64> = (0..m)
        .map(|c| {
            let res: f64 = (0..mat.nrows())
                .map(|r| (mat[(r, c)] - recon[(r, c)]).powi(2))
                .sum();
            let tot: f64 = (0..mat.nrows()).map(|r| mat[(r, c)].powi(2)).sum();
            1.0 - res / tot
        })
        .collect();
    plot_vaf(&curve, a.vaf_threshold, &out("vaf.png"))?;
    plot_synergies(&fit.w, &rec.names, &out("synergies.png"))?;
    let t: Vec<f64> = idx.iter().map(|i| *i as f64 / fs).collect();
    plot_activations(&t, &fit.h, &out("activations.png"))?;
    match a.format {
        Format::Json => println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "input": a.input.display().to_string(),
                "sample_rate_hz": fs,
                "channels": rec.names,
                "frames": mat.nrows(),
                "vaf": curve.iter().map(|p| serde_json::json!({"k": p.k, "vaf": p.fit.vaf, "converged": p.fit.converged})).collect::<Vec<_>>(),
                "chosen_k": chosen,
                "per_muscle_vaf": per_muscle,
                "mvc_envelope_v": mvc,
                "synergies": (0..chosen).map(|s| fit.w.row(s).iter().copied().collect::<Vec<_>>()).collect::<Vec<_>>(),
            }))?
        ),
        Format::Table => {
            println!(
                "{}: {} channels at {fs:.0} Hz, {} envelope frames at {} Hz",
                a.input.display(),
                m,
                mat.nrows(),
                a.rate_hz
            );
            println!("  k   VAF");
            for p in &curve {
                let mark = if p.k == chosen { "  <- chosen" } else { "" };
                println!(
                    "  {}   {:5.1} %{}{mark}",
                    p.k,
                    100.0 * p.fit.vaf,
                    if p.fit.converged {
                        ""
                    } else {
                        " (iteration cap)"
                    }
                );
            }
            println!("synergy weights (unit norm), per-muscle VAF at k = {chosen}:");
            println!(
                "  {:>20} {}",
                "",
                (1..=chosen).map(|s| format!("   s{s}")).collect::<String>()
            );
            for (c, name) in rec.names.iter().enumerate() {
                let ws: String = (0..chosen)
                    .map(|s| format!(" {:5.2}", fit.w[(s, c)]))
                    .collect();
                println!("  {name:>20}{ws}   VAF {:5.1} %", 100.0 * per_muscle[c]);
            }
            println!(
                "normalised by the {} envelope per channel, V (for [synergy] mvc_envelope_v): {}",
                if a.mvc.is_some() {
                    "MVC recording's peak"
                } else {
                    "recording's own peak"
                },
                mvc.iter()
                    .map(|v| format!("{v:.4e}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            println!(
                "wrote envelopes.csv, vaf.csv, synergies.csv, activations.csv and PNGs to {}",
                a.output.display()
            );
        }
    }
    Ok(())
}

fn plot_vaf(curve: &[nmf::CurvePoint], threshold: f64, path: &Path) -> anyhow::Result<()> {
    Figure {
        panels: vec![Panel {
            title: format!(
                "VAF AGAINST K [%], THRESHOLD {:.0} % DASHED",
                100.0 * threshold
            ),
            series: vec![Series {
                label: "VAF".into(),
                points: curve
                    .iter()
                    .map(|p| (p.k as f64, 100.0 * p.fit.vaf))
                    .collect(),
                color: PALETTE[0],
                dashed: false,
            }],
            guides: vec![100.0 * threshold],
        }],
        x_label: "SYNERGIES K".into(),
    }
    .save(path)?;
    Ok(())
}

fn plot_synergies(w: &DMatrix<f64>, names: &[String], path: &Path) -> anyhow::Result<()> {
    let legend: Vec<String> = names
        .iter()
        .enumerate()
        .map(|(i, n)| format!("{i}={}", n.to_uppercase()))
        .collect();
    let panels = (0..w.nrows())
        .map(|s| {
            // Bars as a stair outline over the channel index.
            let mut pts = vec![(-0.5, 0.0)];
            for c in 0..w.ncols() {
                let x = c as f64;
                pts.extend([
                    (x - 0.4, 0.0),
                    (x - 0.4, w[(s, c)]),
                    (x + 0.4, w[(s, c)]),
                    (x + 0.4, 0.0),
                ]);
            }
            pts.push((w.ncols() as f64 - 0.5, 0.0));
            Panel {
                title: format!("SYNERGY {} WEIGHTS", s + 1),
                series: vec![Series {
                    label: format!("S{}", s + 1),
                    points: pts,
                    color: PALETTE[s % PALETTE.len()],
                    dashed: false,
                }],
                guides: vec![],
            }
        })
        .collect();
    Figure {
        panels,
        x_label: format!("CHANNEL {}", legend.join(" ")),
    }
    .save(path)?;
    Ok(())
}

fn plot_activations(t: &[f64], h: &DMatrix<f64>, path: &Path) -> anyhow::Result<()> {
    Figure {
        panels: vec![Panel {
            title: "SYNERGY ACTIVATIONS".into(),
            series: (0..h.ncols())
                .map(|s| Series {
                    label: format!("S{}", s + 1),
                    points: t.iter().enumerate().map(|(r, x)| (*x, h[(r, s)])).collect(),
                    color: PALETTE[s % PALETTE.len()],
                    dashed: false,
                })
                .collect(),
            guides: vec![],
        }],
        x_label: "TIME [S]".into(),
    }
    .save(path)?;
    Ok(())
}

fn train(cli: &Cli, a: &SynergyTrainArgs) -> anyhow::Result<()> {
    let base = ExoConfig::load(cli.config.as_deref())?;
    if a.repetitions == 0 {
        bail!("--repetitions must be at least 1");
    }
    let tasks = sy::protocol(&base, a.repetitions, a.seed)?;
    let sim_s: f64 = tasks.iter().map(|t| t.duration_s).sum();
    eprintln!(
        "training protocol: {} exercises, {sim_s:.0} s simulated",
        tasks.len()
    );
    let mut bar = progress_bar("protocol".into(), tasks.len());
    let data = sy::record_protocol(&tasks, &mut |i, _, _| bar(i))?;
    eprintln!();
    if let Some(path) = &a.data {
        let mut w = std::io::BufWriter::new(
            std::fs::File::create(path)
                .with_context(|| format!("{}: cannot create", path.display()))?,
        );
        let names: Vec<String> = sy::MUSCLES.iter().map(|m| format!("env_{m}")).collect();
        writeln!(
            w,
            "frame,start,{},ankle_vel_radps,knee_vel_radps,hip_vel_radps",
            names.join(",")
        )?;
        for (i, (e, v)) in data.envelopes.iter().zip(&data.velocities).enumerate() {
            let env: Vec<String> = e.iter().map(|x| x.to_string()).collect();
            writeln!(
                w,
                "{i},{},{},{},{},{}",
                u8::from(data.starts.contains(&i)),
                env.join(","),
                v[0],
                v[1],
                v[2]
            )?;
        }
        w.flush()?;
        eprintln!("wrote the training set to {}", path.display());
    }
    let settings = Settings {
        k: a.k,
        history: a.history,
        mlp: exo_models::learning::mlp::TrainOptions {
            max_epochs: a.epochs,
            ..Settings::default().mlp
        },
        seed: a.seed,
        ..Settings::default()
    };
    let setup = sy::setup(&base.synergy);
    let mut nmf_bar = progress_bar(
        "synergies".into(),
        settings.k_max * settings.restarts * 1000,
    );
    let mut epoch_bar = progress_bar("network".into(), a.epochs);
    let mut losses = Vec::new();
    let model = exo_synergy::train::train(&data, &setup, &settings, &mut |p| match p {
        Progress::Nmf(k, r, i) => nmf_bar(((k - 1) * settings.restarts + r) * 1000 + i),
        Progress::Epoch(e, tl, vl) => {
            epoch_bar(e);
            losses.push((e, tl, vl));
        }
    })?;
    eprintln!();
    model.save(&a.output)?;
    let t = &model.training;
    println!("{} frames; VAF against k:", t.frames);
    for (k, v) in &t.vaf_curve {
        let mark = if *k == model.k() { "  <- chosen" } else { "" };
        println!("  k = {k}: {:5.1} %{mark}", 100.0 * v);
    }
    println!(
        "network {} → {} → {} ({:?}), {} epochs; validation RMSE {} rad/s",
        model.features(),
        model
            .network
            .layers
            .iter()
            .take(model.network.layers.len() - 1)
            .map(|l| l.outputs.to_string())
            .collect::<Vec<_>>()
            .join("-"),
        model.joints.len(),
        model.network.hidden,
        t.epochs,
        model
            .joints
            .iter()
            .zip(&t.validation_rmse_radps)
            .map(|(j, r)| format!("{} {r:.3}", ["ankle", "knee", "hip"][usize::from(*j)]))
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!("wrote {}", a.output.display());
    if let Some(dir) = &a.plot {
        std::fs::create_dir_all(dir)?;
        let w = DMatrix::from_fn(model.k(), model.m(), |r, c| model.synergies[r][c]);
        plot_synergies(&w, &model.channel_names, &dir.join("synergies.png"))?;
        Figure {
            panels: vec![Panel {
                title: "TRAINING LOSS (TRAIN SOLID, VALIDATION DASHED)".into(),
                series: vec![
                    Series {
                        label: "TRAIN".into(),
                        points: losses.iter().map(|(e, t, _)| (*e as f64, *t)).collect(),
                        color: PALETTE[0],
                        dashed: false,
                    },
                    Series {
                        label: "VALIDATION".into(),
                        points: losses.iter().map(|(e, _, v)| (*e as f64, *v)).collect(),
                        color: PALETTE[1],
                        dashed: true,
                    },
                ],
                guides: vec![],
            }],
            x_label: "EPOCH".into(),
        }
        .save(&dir.join("loss.png"))?;
        println!("wrote synergies.png and loss.png to {}", dir.display());
    }
    Ok(())
}

/// What `exo synergy evaluate` measured.
#[derive(Clone, Debug, serde::Serialize)]
pub struct Evaluation {
    /// RMS error of the network's velocity against the measured one, per joint, rad/s, over
    /// the frames the network drove.
    pub rmse_radps: [f64; 3],
    /// RMS of the measured velocity per joint over the same frames, rad/s.
    pub rms_measured_radps: [f64; 3],
    /// Share of frames the network drove (the rest fell back to the admittance).
    pub network_share: f64,
    /// Knees then hips with the motion imposed (the thesis's simulation, same joint loop):
    /// trunk range, deg.
    pub imposed_trunk_deg: [f64; 2],
    /// Knees then hips driven through the network: trunk range, deg.
    pub network_trunk_deg: [f64; 2],
    /// Knees then hips through the network: final knee and hip angles, deg (intended −90°, 120°).
    pub network_final_knee_hip_deg: [f64; 2],
    /// Knees then hips through the network: share of frames the network drove.
    pub network_scenario_share: f64,
    /// Knees then hips through the network: the joint loop's mode at the end (`Track` when
    /// the exercise completed, `SafeHold` when the body left its plausible range).
    pub network_final_mode: String,
    /// Knees then hips imposed: the joint loop's mode at the end.
    pub imposed_final_mode: String,
}

/// Evaluates the model at `model_path` on `base`: a fresh protocol (seed) and knees-then-hips.
pub fn evaluate_model(
    base: &ExoConfig,
    model_path: &Path,
    seed: u64,
    progress: &mut dyn FnMut(usize, usize),
) -> anyhow::Result<(Evaluation, Vec<Recording>, Recording, Recording)> {
    let model = SynergyModel::load(model_path)?;
    let mut cfg = base.clone();
    cfg.synergy.model = model_path.display().to_string();
    model.check_against(
        cfg.synergy.sample_rate_hz,
        cfg.synergy.channels,
        &cfg.synergy.chain,
    )?;
    let tasks = sy::protocol(&cfg, 4, seed)?;
    let total = tasks.len() + 2;
    let mut recs = Vec::new();
    let (mut se, mut ss, mut n, mut frames) = ([0.0; 3], [0.0; 3], 0usize, 0usize);
    for (i, t) in tasks.iter().enumerate() {
        progress(i, total);
        let mut c = t.config.clone();
        c.synergy.model = cfg.synergy.model.clone();
        let r = sy::record(&c, t.duration_s)?;
        for f in 0..r.t_s.len() {
            frames += 1;
            if r.source[f] == exo_types::IntentSource::Network as u8 {
                n += 1;
                for j in 0..3 {
                    se[j] += (r.intent_radps[f][j] - r.velocities[f][j]).powi(2);
                    ss[j] += r.velocities[f][j].powi(2);
                }
            }
        }
        recs.push(r);
    }
    let mut net_cfg = exo_chain::scenario::load("knees_then_hips_network")?;
    net_cfg.synergy.model = cfg.synergy.model.clone();
    let duration = net_cfg.cartesian.exercise.duration_s;
    progress(tasks.len(), total);
    let imposed = sy::record(&sy::imposed(&net_cfg), duration)?;
    progress(tasks.len() + 1, total);
    let net = sy::record(&net_cfg, duration)?;
    progress(total, total);
    let range = |r: &Recording| {
        let (lo, hi) = r
            .trunk_rad()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), v| {
                (l.min(v), h.max(v))
            });
        [lo.to_degrees(), hi.to_degrees()]
    };
    let nn = n.max(1) as f64;
    let share = |r: &Recording| {
        r.source
            .iter()
            .filter(|s| **s == exo_types::IntentSource::Network as u8)
            .count() as f64
            / r.source.len().max(1) as f64
    };
    let last = net.angle_rad.last().copied().unwrap_or([f64::NAN; 3]);
    Ok((
        Evaluation {
            rmse_radps: se.map(|v| (v / nn).sqrt()),
            rms_measured_radps: ss.map(|v| (v / nn).sqrt()),
            network_share: n as f64 / frames.max(1) as f64,
            imposed_trunk_deg: range(&imposed),
            network_trunk_deg: range(&net),
            network_final_knee_hip_deg: [last[1].to_degrees(), last[2].to_degrees()],
            network_scenario_share: share(&net),
            network_final_mode: net.final_mode.name().to_string(),
            imposed_final_mode: imposed.final_mode.name().to_string(),
        },
        recs,
        imposed,
        net,
    ))
}

fn evaluate(cli: &Cli, a: &SynergyEvaluateArgs) -> anyhow::Result<()> {
    let base = ExoConfig::load(cli.config.as_deref())?;
    let mut bar = progress_bar("evaluate".into(), 14);
    let (e, recs, imposed, net) = evaluate_model(&base, &a.model, a.seed, &mut |i, _| bar(i))?;
    eprintln!();
    match a.format {
        Format::Json => println!("{}", serde_json::to_string_pretty(&e)?),
        Format::Table => {
            println!(
                "fresh protocol (seed {}), network against measured joint velocity:",
                a.seed
            );
            for (j, name) in ["ankle", "knee", "hip"].iter().enumerate() {
                println!(
                    "  {name:>5}: RMSE {:.3} rad/s (measured RMS {:.3} rad/s)",
                    e.rmse_radps[j], e.rms_measured_radps[j]
                );
            }
            println!(
                "  network drove {:.1} % of the frames",
                100.0 * e.network_share
            );
            println!("knees then hips (digest 003 §8.3; scenario knees_then_hips_network):");
            println!(
                "  motion imposed:       trunk {:6.1}° … {:6.1}°, joint loop ends in {}",
                e.imposed_trunk_deg[0], e.imposed_trunk_deg[1], e.imposed_final_mode
            );
            println!(
                "  through the network:  trunk {:6.1}° … {:6.1}°, final knee {:.1}°, hip {:.1}°, network {:.1} % of frames, joint loop ends in {}",
                e.network_trunk_deg[0],
                e.network_trunk_deg[1],
                e.network_final_knee_hip_deg[0],
                e.network_final_knee_hip_deg[1],
                100.0 * e.network_scenario_share,
                e.network_final_mode
            );
        }
    }
    if let Some(dir) = &a.plot {
        std::fs::create_dir_all(dir)?;
        let mut t_off = 0.0;
        let mut panels: Vec<Panel> = ["ANKLE", "KNEE", "HIP"]
            .iter()
            .map(|n| Panel {
                title: format!("{n} VELOCITY [RAD/S]: MEASURED SOLID, NETWORK DASHED"),
                ..Panel::default()
            })
            .collect();
        let mut meas = vec![Vec::new(); 3];
        let mut pred = vec![Vec::new(); 3];
        for r in &recs {
            for f in 0..r.t_s.len() {
                for j in 0..3 {
                    meas[j].push((t_off + r.t_s[f], r.velocities[f][j]));
                    pred[j].push((t_off + r.t_s[f], r.intent_radps[f][j]));
                }
            }
            t_off += r.t_s.last().copied().unwrap_or(0.0);
        }
        for (j, p) in panels.iter_mut().enumerate() {
            p.series = vec![
                Series {
                    label: "MEASURED".into(),
                    points: meas[j].clone(),
                    color: PALETTE[0],
                    dashed: false,
                },
                Series {
                    label: "NETWORK".into(),
                    points: pred[j].clone(),
                    color: PALETTE[1],
                    dashed: true,
                },
            ];
        }
        Figure {
            panels,
            x_label: "PROTOCOL TIME [S]".into(),
        }
        .save(&dir.join("velocity.png"))?;
        let trunk = |r: &Recording| {
            r.t_s
                .iter()
                .zip(r.trunk_rad())
                .map(|(t, v)| (*t, v.to_degrees()))
                .collect::<Vec<_>>()
        };
        Figure {
            panels: vec![Panel {
                title: "KNEES THEN HIPS: TRUNK [DEG], IMPOSED SOLID, THROUGH THE NETWORK DASHED"
                    .into(),
                series: vec![
                    Series {
                        label: "IMPOSED".into(),
                        points: trunk(&imposed),
                        color: PALETTE[0],
                        dashed: false,
                    },
                    Series {
                        label: "NETWORK".into(),
                        points: trunk(&net),
                        color: PALETTE[1],
                        dashed: true,
                    },
                ],
                guides: vec![0.0],
            }],
            x_label: "TIME [S]".into(),
        }
        .save(&dir.join("knees_then_hips_trunk.png"))?;
        println!(
            "wrote velocity.png and knees_then_hips_trunk.png to {}",
            dir.display()
        );
    }
    Ok(())
}
