//! The presets' multi-view schedule: PGSR's released code starts the multi-view losses with the
//! single-view term (7000 of 30000 iterations), once densification has settled; switched on at
//! iteration 0 they wreck early training from a random start on dense rigs (measured; the
//! behaviour on a synthesised dense rig is tested in `eval/tests/multiview_schedule.rs`).

use train::{Preset, TrainConfig};

#[test]
fn presets_start_the_multi_view_losses_after_densification_has_settled() {
    for preset in [
        Preset::Fast,
        Preset::NerfSynthetic,
        Preset::Dtu,
        Preset::Tnt,
        Preset::Mip360,
    ] {
        let c = preset.config();
        // PGSR starts both geometric regularisers together; ours follows.
        assert_eq!(c.multi_view_from, c.single_view_from, "{preset:?}");
        assert!(
            c.multi_view_from >= c.densify_from + 5 * c.densify_interval
                && c.multi_view_from < c.iterations,
            "{preset:?}: multi-view from {} of {}",
            c.multi_view_from,
            c.iterations
        );
    }
    let d = TrainConfig::default();
    assert_eq!(d.multi_view_from, d.single_view_from);
}
