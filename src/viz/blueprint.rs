//! The viewer layout (Rerun blueprint), written from Rust.
//!
//! rerun 0.36's Rust `rerun::blueprint` builder has containers and views but no per-entity
//! `EntityBehavior` override (the Python SDK's `overrides={path: EntityBehavior(visible=False)}`),
//! which is what hides an entity in one view while keeping it logged. So this module writes the
//! same blueprint archetypes the SDK builder writes (`ContainerBlueprint`, `ViewBlueprint`,
//! `ViewContents`, `ViewportBlueprint`) into a blueprint store of its own, plus `EntityBehavior`
//! at each view's per-entity override path, and sends that store through the recording stream
//! with an activation command (the same path `Blueprint::send` takes).

use rerun::external::re_log_types::{BlueprintActivationCommand, LogMsg};
use rerun::external::re_sdk_types::blueprint::archetypes::{
    ContainerBlueprint, EntityBehavior, PanelBlueprint, TimePanelBlueprint, ViewBlueprint, ViewContents, ViewportBlueprint,
};
use rerun::external::re_sdk_types::blueprint::components::{
    AutoLayout, AutoViews, ColumnShare, ContainerKind, IncludedContent, PanelState, QueryExpression, RootContainer, RowShare, TimelineName,
    ViewClass,
};
use rerun::external::re_sdk_types::components::Name;
use rerun::external::re_sdk_types::datatypes::{Bool, Float32};
use rerun::external::uuid::Uuid;
use rerun::{EntityPath, RecordingStream, RecordingStreamBuilder, RecordingStreamResult};

/// A view: its class (`"3D"`, `"2D"`, `"TimeSeries"`, `"TextLog"`), origin, content queries
/// and the entities it hides by default.
pub struct View {
    id: Uuid,
    class: &'static str,
    name: String,
    origin: String,
    contents: Vec<String>,
    hidden: Vec<String>,
}

impl View {
    pub fn new(class: &'static str, name: impl Into<String>, origin: impl Into<String>) -> View {
        View {
            id: Uuid::new_v4(),
            class,
            name: name.into(),
            origin: origin.into(),
            contents: vec!["$origin/**".into()],
            hidden: Vec::new(),
        }
    }
    /// Replaces the content queries (`+ path/**`, `- path/**`).
    pub fn contents(mut self, queries: impl IntoIterator<Item = impl Into<String>>) -> View {
        self.contents = queries.into_iter().map(Into::into).collect();
        self
    }
    /// Hides `entity` (and its subtree: visibility propagates down) in this view.
    pub fn hide(mut self, entity: impl Into<String>) -> View {
        self.hidden.push(entity.into());
        self
    }
}

/// A container of views and containers.
pub enum Node {
    View(View),
    Container {
        id: Uuid,
        kind: ContainerKind,
        name: Option<String>,
        children: Vec<Node>,
        /// Column shares (horizontal, grid) or row shares (vertical).
        shares: Vec<f32>,
        grid_columns: Option<u32>,
    },
}

impl Node {
    fn container(kind: ContainerKind, name: Option<&str>, children: Vec<Node>, shares: &[f32]) -> Node {
        Node::Container {
            id: Uuid::new_v4(),
            kind,
            name: name.map(str::to_owned),
            children,
            shares: shares.to_vec(),
            grid_columns: None,
        }
    }
    pub fn horizontal(children: Vec<Node>, shares: &[f32]) -> Node {
        Self::container(ContainerKind::Horizontal, None, children, shares)
    }
    pub fn vertical(children: Vec<Node>, shares: &[f32]) -> Node {
        Self::container(ContainerKind::Vertical, None, children, shares)
    }
    pub fn tabs(children: Vec<Node>) -> Node {
        Self::container(ContainerKind::Tabs, None, children, &[])
    }
    /// A grid with `columns` columns (`None`: the viewer picks).
    pub fn grid(name: &str, children: Vec<Node>, columns: Option<u32>) -> Node {
        let mut g = Self::container(ContainerKind::Grid, Some(name), children, &[]);
        if let Node::Container { grid_columns, .. } = &mut g {
            *grid_columns = columns;
        }
        g
    }

    fn path(&self) -> String {
        match self {
            Node::View(v) => format!("view/{}", v.id),
            Node::Container { id, .. } => format!("container/{id}"),
        }
    }

    fn log(&self, bp: &RecordingStream) -> RecordingStreamResult<()> {
        match self {
            Node::View(v) => {
                let path = self.path();
                bp.log(
                    format!("{path}/ViewContents"),
                    &ViewContents::new(v.contents.iter().map(|q| QueryExpression(q.clone().into()))),
                )?;
                let arch = ViewBlueprint::new(ViewClass(v.class.into()))
                    .with_display_name(Name(v.name.clone().into()))
                    .with_space_origin(v.origin.clone());
                bp.log(path, &arch)?;
                for e in &v.hidden {
                    let at = ViewContents::blueprint_base_visualizer_path_for_entity(v.id, &EntityPath::from(e.as_str()));
                    bp.log(at, &EntityBehavior::new().with_visible(false))?;
                }
                Ok(())
            }
            Node::Container {
                kind,
                name,
                children,
                shares,
                grid_columns,
                ..
            } => {
                for c in children {
                    c.log(bp)?;
                }
                let mut arch = ContainerBlueprint::new(*kind).with_contents(children.iter().map(|c| IncludedContent(c.path().into())));
                if let Some(n) = name {
                    arch = arch.with_display_name(Name(n.clone().into()));
                }
                if !shares.is_empty() {
                    arch = match kind {
                        ContainerKind::Vertical => arch.with_row_shares(shares.iter().map(|&s| RowShare(Float32(s)))),
                        _ => arch.with_col_shares(shares.iter().map(|&s| ColumnShare(Float32(s)))),
                    };
                }
                if let Some(g) = grid_columns {
                    arch = arch.with_grid_columns(rerun::external::re_sdk_types::blueprint::components::GridColumns(
                        rerun::external::re_sdk_types::datatypes::UInt32(*g),
                    ));
                }
                bp.log(self.path(), &arch)
            }
        }
    }
}

/// Writes `root` as the blueprint of `rec`'s application and sends it (active and default).
pub fn send(rec: &RecordingStream, app_id: &'static str, root: &Node) -> RecordingStreamResult<()> {
    let (bp, storage) = RecordingStreamBuilder::new(app_id)
        .recording_id(Uuid::new_v4().to_string())
        .blueprint()
        .memory()?;
    // The viewer recognises blueprint data by this timeline.
    bp.set_time_sequence("blueprint", 0);
    root.log(&bp)?;
    let mut viewport = ViewportBlueprint::new()
        .with_auto_layout(AutoLayout(Bool(false)))
        .with_auto_views(AutoViews(Bool(false)));
    if let Node::Container { id, .. } = root {
        viewport = viewport.with_root_container(RootContainer((*id).into()));
    }
    bp.log("viewport", &viewport)?;
    // The views get the room: selection panel collapsed, the time panel down to its play bar
    // (on the `frame` timeline, which every frame has).
    bp.log("selection_panel", &PanelBlueprint::new().with_state(PanelState::Collapsed))?;
    bp.log(
        "time_panel",
        &TimePanelBlueprint::new()
            .with_state(PanelState::Collapsed)
            .with_timeline(TimelineName("frame".into())),
    )?;
    let msgs: Vec<LogMsg> = storage.take();
    let Some(blueprint_id) = msgs.iter().find_map(|m| match m {
        LogMsg::SetStoreInfo(info) => Some(info.info.store_id.clone()),
        _ => None,
    }) else {
        return Ok(());
    };
    rec.send_blueprint(
        msgs,
        BlueprintActivationCommand {
            blueprint_id,
            make_active: true,
            make_default: true,
        },
    );
    Ok(())
}
