//! `exo imu sts`.

use crate::cli::{AccUnit, AxisArg, Format, ImuStsArgs, SexArg};
use crate::imu::{parse_column_map, read_recording};
use crate::sts::{STANDARD_G, analyse_recording, auto_acc_scale, match_labels, read_labels};
use anyhow::Context;
use exo_models::analysis::sts::{
    Analysis, FlexionAxis, MovementKind, Sex, StsParams, chair_stand_below_average,
    chair_stand_threshold,
};
use exo_plot::{Figure, PALETTE, Panel, Series};
use nalgebra::Vector3;

fn axis(a: AxisArg) -> FlexionAxis {
    let v = |x: f64, y: f64, z: f64| FlexionAxis::Sensor(Vector3::new(x, y, z));
    match a {
        AxisArg::Auto => FlexionAxis::Auto,
        AxisArg::X => v(1.0, 0.0, 0.0),
        AxisArg::NegX => v(-1.0, 0.0, 0.0),
        AxisArg::Y => v(0.0, 1.0, 0.0),
        AxisArg::NegY => v(0.0, -1.0, 0.0),
        AxisArg::Z => v(0.0, 0.0, 1.0),
        AxisArg::NegZ => v(0.0, 0.0, -1.0),
    }
}

fn kind_name(k: MovementKind) -> &'static str {
    match k {
        MovementKind::StandToSit => "stand-to-sit",
        MovementKind::SitToStand => "sit-to-stand",
        MovementKind::Other => "other",
    }
}

/// Runs the subcommand.
pub fn execute(args: &ImuStsArgs) -> anyhow::Result<()> {
    if !(args.beta.is_finite() && args.beta >= 0.0) {
        anyhow::bail!("--beta {}: must be finite and >= 0", args.beta);
    }
    let sex = args.sex.map(|s| match s {
        SexArg::M => Sex::Male,
        SexArg::F => Sex::Female,
    });
    if let Some(age) = args.age {
        if sex.is_none() {
            anyhow::bail!("--age needs --sex m|f for the CDC table");
        }
        if chair_stand_threshold(age, Sex::Male).is_none() {
            anyhow::bail!("--age {age}: the CDC table covers ages 60 to 94");
        }
    }
    let map = parse_column_map(&args.columns)?;
    let rec = read_recording(&args.input, &map)?;
    let scale = match args.acc_unit {
        AccUnit::Auto => auto_acc_scale(&rec)?,
        AccUnit::G => STANDARD_G,
        AccUnit::Mps2 => 1.0,
    };
    let labels = args.labels.as_deref().map(read_labels).transpose()?;
    let n = rec.t.len();
    let progress = crate::imu::progress_bar(format!("orientation {}", args.input.display()), n);
    let upright = match args.upright_axis {
        None => None,
        Some(AxisArg::Auto) => anyhow::bail!("--upright-axis: name a sensor axis (x, -x, ...)"),
        Some(a) => match axis(a) {
            FlexionAxis::Sensor(v) => Some([v.x, v.y, v.z]),
            FlexionAxis::Auto => None,
        },
    };
    let params = StsParams {
        upright_axis: upright,
        ..StsParams::default()
    };
    let (a, bias) = analyse_recording(
        &rec,
        scale,
        axis(args.flexion_axis),
        args.beta,
        &params,
        progress,
    )
    .with_context(|| format!("{}", args.input.display()))?;
    eprintln!(
        "\rorientation {}: done ({n} samples){:25}",
        args.input.display(),
        ""
    );
    match &bias {
        Some(b) => eprintln!(
            "accelerometer bias from {} still windows: [{:.4}, {:.4}, {:.4}], |g| {:.4} (residual {:.4}), removed",
            b.windows, b.bias[0], b.bias[1], b.bias[2], b.radius, b.residual
        ),
        None => eprintln!("accelerometer bias: the still windows do not determine it; not removed"),
    }
    let matches = labels.as_ref().map(|l| match_labels(&a, l));
    let stands = a.chair_stands(30.0);
    let cdc = match (args.age, sex) {
        (Some(age), Some(sex)) => chair_stand_below_average(stands, age, sex),
        _ => None,
    };
    if let Some(path) = &args.plot {
        write_plot(path, &rec.t, &a, &params, labels.as_deref())?;
    }
    match args.format {
        Format::Json => {
            let j = serde_json::json!({
                "input": args.input.display().to_string(),
                "samples": n,
                "beta": args.beta,
                "accel_bias": bias,
                "analysis": a,
                "chair_stands_30s": stands,
                "cdc_below_average": cdc,
                "labels": matches.as_ref().map(|(m, extra)| serde_json::json!({
                    "matches": m, "unlabelled_detections": extra })),
            });
            println!("{}", serde_json::to_string_pretty(&j)?);
        }
        Format::Table => print_table(args, &a, stands, cdc, matches.as_ref()),
    }
    Ok(())
}

fn print_table(
    args: &ImuStsArgs,
    a: &Analysis,
    stands: u32,
    cdc: Option<bool>,
    matches: Option<&(Vec<crate::sts::LabelMatch>, usize)>,
) {
    let deg = 180.0 / std::f64::consts::PI;
    println!(
        "{}: {:.1} Hz, gravity {:.3} m/s², {} movement(s), {} stand-to-sit, {} sit-to-stand, {} cycle(s)",
        args.input.display(),
        a.sample_rate_hz,
        a.gravity_mps2,
        a.movements.len(),
        a.of(MovementKind::StandToSit).count(),
        a.of(MovementKind::SitToStand).count(),
        a.cycles.len()
    );
    println!(
        "{:<13} {:>8} {:>8} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7} {:>7}  note",
        "movement",
        "start s",
        "end s",
        "dur s",
        "maxflex°",
        "maxext°",
        "flexrng°",
        "extrng°",
        "ωflex/s",
        "ωext/s",
        "V m",
        "AP m"
    );
    for m in &a.movements {
        println!(
            "{:<13} {:>8.2} {:>8.2} {:>7.2} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>8.2} {:>8.2} {:>7.3} {:>7.3}  {}",
            kind_name(m.kind),
            m.start_s,
            m.end_s,
            m.duration_s,
            m.max_flexion_rad * deg,
            m.max_extension_rad * deg,
            m.flexion_range_rad * deg,
            m.extension_range_rad * deg,
            m.peak_flexion_rate_radps,
            m.peak_extension_rate_radps,
            m.vertical_m,
            m.antero_posterior_m,
            m.reason.unwrap_or("")
        );
    }
    println!(
        "(rates in rad/s; angles from the posture at each movement's start, flexion positive)"
    );
    for c in &a.cycles {
        println!(
            "cycle: stand-to-sit {:.2} s, sitting {:.2} s, sit-to-stand {:.2} s, whole {:.2} s",
            a.movements[c.stand_to_sit].duration_s,
            c.sitting_s,
            a.movements[c.sit_to_stand].duration_s,
            c.whole_s
        );
    }
    match cdc {
        Some(b) => println!(
            "30-second chair stands: {stands} ({} for age {} {}, CDC STEADI)",
            if b {
                "BELOW AVERAGE: fall risk"
            } else {
                "not below average"
            },
            args.age.unwrap_or(0),
            if args.sex == Some(SexArg::M) {
                "men"
            } else {
                "women"
            }
        ),
        None => println!("30-second chair stands (from the first transition): {stands}"),
    }
    if let Some((ms, extra)) = matches {
        println!("labelled events:");
        for m in ms {
            match (m.start_error_s, m.end_error_s) {
                (Some(s), Some(e)) => println!(
                    "  {:<13} {:>8.2}–{:<8.2} found: start error {:+.2} s, end error {:+.2} s",
                    kind_name(m.label.kind),
                    m.label.start_s,
                    m.label.end_s,
                    s,
                    e
                ),
                _ => println!(
                    "  {:<13} {:>8.2}–{:<8.2} NOT FOUND",
                    kind_name(m.label.kind),
                    m.label.start_s,
                    m.label.end_s
                ),
            }
        }
        println!("  detected transitions with no label: {extra}");
    }
}

fn write_plot(
    path: &std::path::Path,
    t: &[f64],
    a: &Analysis,
    p: &StsParams,
    labels: Option<&[crate::sts::Label]>,
) -> anyhow::Result<()> {
    let step = (t.len() / 4000).max(1);
    let rate: Vec<(f64, f64)> = t
        .iter()
        .zip(&a.tilt_rate_radps)
        .step_by(step)
        .map(|(t, r)| (*t, *r))
        .collect();
    let code = |k: MovementKind| match k {
        MovementKind::StandToSit => -1.0,
        MovementKind::SitToStand => 1.0,
        MovementKind::Other => 0.5,
    };
    let mut found = vec![(t[0], 0.0)];
    for m in &a.movements {
        found.extend([
            (m.start_s, 0.0),
            (m.start_s, code(m.kind)),
            (m.end_s, code(m.kind)),
            (m.end_s, 0.0),
        ]);
    }
    found.push((t[t.len() - 1], 0.0));
    let mut series = vec![Series {
        label: "DETECTED (+1 SIT-TO-STAND, -1 STAND-TO-SIT, 0.5 OTHER)".into(),
        points: found,
        color: PALETTE[1],
        dashed: false,
    }];
    if let Some(ls) = labels {
        let mut pts = vec![(t[0], 0.0)];
        for l in ls {
            let c = code(l.kind) * 0.9;
            pts.extend([
                (l.start_s, 0.0),
                (l.start_s, c),
                (l.end_s, c),
                (l.end_s, 0.0),
            ]);
        }
        pts.push((t[t.len() - 1], 0.0));
        series.push(Series {
            label: "LABELLED".into(),
            points: pts,
            color: PALETTE[0],
            dashed: true,
        });
    }
    let fig = Figure {
        panels: vec![
            Panel {
                title: "LOW-PASSED TILT RATE [RAD/S], ONSET AND EDGE THRESHOLDS DASHED GREY".into(),
                series: vec![Series {
                    label: "TILT RATE".into(),
                    points: rate,
                    color: PALETTE[0],
                    dashed: false,
                }],
                guides: vec![p.onset_radps, p.edge_radps],
            },
            Panel {
                title: "TRANSITIONS".into(),
                series,
                guides: vec![],
            },
        ],
        x_label: "TIME [S]".into(),
    };
    fig.save(path)?;
    Ok(())
}
