//! Every thesis exercise in lock-step, asserted against the behaviour the thesis reports
//! (digest 003 §6, §8). Tolerances and the cases where our model differs are in the README's
//! scenario table.

use exo_chain::scenario;
use exo_chain::sim::{SimResult, simulate};

fn run(name: &str) -> SimResult {
    let cfg = scenario::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
    simulate(&cfg, None).unwrap_or_else(|e| panic!("{name}: {e}"))
}

#[test]
fn a2_and_b1_lose_balance_and_their_references_are_flagged_infeasible() {
    // Digest 003 §6.3: "ZMP_x leaves [−0.05, +0.15] m during the trunk transition"; §8.4: "ZMP_x
    // reaches ≈ 17 cm". §6.4: both COG_x references ask for more ZMP than the foot offers.
    for name in ["a2", "b1"] {
        let r = run(name);
        assert!(r.score.completed, "{name}: {:?}", r.score);
        assert!(!r.score.zmp_inside_polygon, "{name}: {:?}", r.score);
        assert!(r.score.zmp_max_x_m > 0.15, "{name}: {:?}", r.score);
        assert!(!r.feasibility.feasible(), "{name}: {:?}", r.feasibility);
        assert!(r.peak_torque_nm <= 500.0 + 1e-9);
    }
    // Stand-to-sit's own reference is feasible.
    assert!(run("stand_to_sit").feasibility.feasible());
}

#[test]
fn a1_and_a2_ask_for_more_height_than_the_body_has_with_the_trunk_at_60_degrees() {
    // Digest 003 §6.2/§6.3 end at trunk 60°, COG_z 0.8 m and COG_x 0 (A1) or 0.15 m (A2). With
    // straight legs this body holds its COG at most at 0.737 m / 0.777 m there, so the end of
    // both exercises is out of reach for any controller (the thesis's A1 heights are printed
    // in another frame, 0.587 → 0.48 m; its body model is not printed).
    for (name, highest) in [("a1", 0.737), ("a2", 0.777)] {
        let r = run(name);
        let u = r
            .feasibility
            .reach
            .unwrap_or_else(|| panic!("{name}: {:?}", r.feasibility));
        let h = u.highest_m.unwrap();
        assert!((h - highest).abs() < 0.003, "{name}: {u:?}");
        assert!(u.asked_m - h > 0.02, "{name}: {u:?}");
        assert!(r.score.cog_z_max_error_m > 0.02, "{name}: {:?}", r.score);
    }
    // The other automatic exercises stay within reach.
    for name in ["stand_to_sit", "sts_cycle"] {
        let r = run(name);
        assert!(r.feasibility.reach.is_none(), "{name}: {}", r.feasibility);
    }
}

#[test]
fn knees_then_hips_is_uncoordinated_and_the_simultaneous_variant_is_not() {
    // Digest 003 §8.3: the trunk runs to ≈ −80° while the knees move (the thesis's
    // uncoordinated motion); moving knees and hips together avoids it (Fig. 3.16).
    let apart = run("knees_then_hips");
    assert!(
        apart.score.trunk_min_rad < (-40f64).to_radians(),
        "{:?}",
        apart.score
    );
    assert!(!apart.score.zmp_inside_polygon, "{:?}", apart.score);
    let together = run("knees_and_hips_together");
    assert!(
        together.score.trunk_min_rad > (-5f64).to_radians(),
        "{:?}",
        together.score
    );
    assert!(together.score.completed);
    for r in [&apart, &together] {
        assert!(r.peak_torque_nm <= 500.0 + 1e-9);
    }
}

#[test]
fn every_shipped_scenario_simulates_within_the_torque_limit() {
    for (name, _) in scenario::SCENARIOS {
        let r = run(name);
        assert!(r.peak_torque_nm <= 500.0 + 1e-9, "{name}");
        assert!(r.rows.len() > 500, "{name}: {} rows", r.rows.len());
        for row in &r.rows {
            assert!(row.values.iter().all(|v| v.is_finite()), "{name}: {row:?}");
        }
    }
}
