//! The layouts a recording opens with: for a trial, the 3D scene and the images on top and
//! the plots below; for a campaign, the reward and the optimiser's mean and step size.

use rerun::blueprint::components::PanelState;
use rerun::blueprint::{
    Blueprint, BlueprintPanel, ContainerLike, Horizontal, SelectionPanel, Spatial2DView,
    Spatial3DView, Tabs, TextDocumentView, TextLogView, TimePanel, TimeSeriesView, Vertical,
};

use super::paths::*;

fn plot(name: &str, contents: &[&str]) -> ContainerLike {
    TimeSeriesView::new(name)
        .with_origin("/")
        .with_contents(contents.iter().map(|c| format!("+ /{c}")))
        .into()
}

fn image_view(name: &str, layers: &[&str]) -> ContainerLike {
    Spatial2DView::new(name)
        .with_origin(format!("/{IMAGE}"))
        .with_contents(layers.iter().map(|l| format!("+ /{l}")))
        .into()
}

/// The trial layout: 3D scene | colour with mask and markers | depth (and the ground-truth
/// mask on simulated trials) on top; theta_z, points, reward and servos below. Time is the
/// default timeline (arm pose and servos have no frame index).
pub fn trial(has_truth: bool) -> Blueprint {
    let scene = Spatial3DView::new("3D: clouds, fingertip box, axis")
        .with_origin(format!("/{WORLD}"))
        .with_contents([
            format!("+ /{WORLD}/**"),
            format!("- /{DEPTH}"),
            format!("- /{TRUTH_MASK}"),
        ]);
    let colour = image_view(
        "colour + mask + markers",
        &[RGB, MASK, MARKERS, MARKERS_SEEN],
    );
    let mut second: Vec<ContainerLike> = vec![image_view("depth", &[DEPTH])];
    if has_truth {
        second.push(image_view(
            "ground-truth mask",
            &[RGB, TRUTH_MASK, TRUTH_MARKERS],
        ));
    }
    second.push(
        TextDocumentView::new("summary")
            .with_origin(format!("/{SUMMARY}"))
            .into(),
    );
    second.push(
        TextLogView::new("phases")
            .with_origin(format!("/{PHASE}"))
            .into(),
    );
    let top = Horizontal::new([scene.into(), colour, Tabs::new(second).into()])
        .with_column_shares([1.2, 1.0, 1.0]);
    let bottom = Horizontal::new([
        plot(
            "theta_z (rad)",
            &[THETA_Z, THETA_Z_UNWRAPPED, THETA_Z_UNWRAPPED_TRUTH],
        ),
        plot("points in the fingertip box", &[POINTS, POINTS_THRESHOLD]),
        plot("reward so far", &[REWARD, R_ROT, P_FALL, HELD, HELD_TRUTH]),
        plot(
            "servo goal and position (deg)",
            &[
                &format!("{SERVO_COMMAND}/**"),
                &format!("{SERVO_POSITION}/**"),
            ],
        ),
    ]);
    Blueprint::new(Vertical::new([top.into(), bottom.into()]).with_row_shares([1.3, 1.0]))
        .with_time_panel(
            TimePanel::new()
                .with_timeline(TIME)
                .with_state(PanelState::Expanded),
        )
        .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
        .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
}

/// The campaign layout: rewards and step size on top, the mean below, the summary beside.
pub fn campaign(parameters: &[String]) -> Blueprint {
    campaign_layout(parameters, false)
}

/// The live campaign layout: [`campaign`]'s, with the best reward so far beside each
/// generation's and the loop's phase in place of the summary (written only at the end).
pub fn live_campaign(parameters: &[String]) -> Blueprint {
    campaign_layout(parameters, true)
}

fn campaign_layout(parameters: &[String], live: bool) -> Blueprint {
    let servo: Vec<String> = parameters
        .iter()
        .filter(|p| p.ends_with("_deg"))
        .map(|p| format!("{MEAN}/{p}"))
        .collect();
    let servo: Vec<&str> = servo.iter().map(String::as_str).collect();
    let delay = format!("{MEAN}/catch_delay_secs");
    let grasp = format!("{MEAN}/grasp_offset_mm");
    let mut mean_views = vec![
        plot("CMA-ES mean: servo deltas (deg)", &servo),
        plot("CMA-ES mean: catch delay (s)", &[&delay]),
    ];
    if parameters.iter().any(|p| p == "grasp_offset_mm") {
        mean_views.push(plot("CMA-ES mean: grasp offset (mm)", &[&grasp]));
    }
    let side: ContainerLike = if live {
        TextLogView::new("phase")
            .with_origin(format!("/{LIVE_PHASE}"))
            .into()
    } else {
        TextDocumentView::new("campaign")
            .with_origin(format!("/{CAMPAIGN_SUMMARY}"))
            .into()
    };
    let rewards: &[&str] = if live {
        &[CANDIDATE_REWARDS, BEST_REWARD, MEAN_REWARD, BEST_SO_FAR]
    } else {
        &[CANDIDATE_REWARDS, BEST_REWARD, MEAN_REWARD]
    };
    let top = Horizontal::new([
        plot("reward per candidate", rewards),
        plot("successes per generation", &[SUCCESSES]),
        plot("CMA-ES step size", &[SIGMA]),
        side,
    ]);
    Blueprint::new(Vertical::new([
        top.into(),
        Horizontal::new(mean_views).into(),
    ]))
    .with_time_panel(
        TimePanel::new()
            .with_timeline(GENERATION)
            .with_state(PanelState::Collapsed),
    )
    .with_blueprint_panel(BlueprintPanel::new().with_state(PanelState::Collapsed))
    .with_selection_panel(SelectionPanel::new().with_state(PanelState::Collapsed))
}
