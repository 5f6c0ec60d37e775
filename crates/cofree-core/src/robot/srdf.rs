//! The parts of MoveIt's SRDF that the clearance check needs: disabled collision pairs and
//! the arm chain groups.

use std::path::Path;

use crate::error::{CoreError, Result};

/// A `<disable_collisions link1=".." link2=".." reason=".."/>` entry.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DisabledPair {
    /// First link.
    pub link1: String,
    /// Second link.
    pub link2: String,
    /// MoveIt's reason (`Adjacent`, `Never`, `Default`, ...).
    pub reason: String,
}

/// A `<group name=".."><chain base_link=".." tip_link=".."/></group>` entry.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ChainGroup {
    /// Group name (e.g. `left_arm`).
    pub name: String,
    /// Chain base link.
    pub base: String,
    /// Chain tip link.
    pub tip: String,
}

/// The parsed SRDF.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Srdf {
    /// Disabled link pairs.
    pub disabled: Vec<DisabledPair>,
    /// Chain groups.
    pub chains: Vec<ChainGroup>,
}

impl Srdf {
    /// Parses SRDF text; `path` only labels errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self> {
        let err = |message: String| CoreError::Srdf {
            path: path.to_path_buf(),
            message,
        };
        let doc = roxmltree::Document::parse(text).map_err(|e| err(e.to_string()))?;
        let root = doc.root_element();
        if root.tag_name().name() != "robot" {
            return Err(err(format!(
                "root element is <{}>, expected <robot>",
                root.tag_name().name()
            )));
        }
        let mut out = Srdf::default();
        for node in root.children().filter(roxmltree::Node::is_element) {
            let line = doc.text_pos_at(node.range().start).row;
            match node.tag_name().name() {
                "disable_collisions" => {
                    let attr = |name: &str| {
                        node.attribute(name).map(str::to_owned).ok_or_else(|| {
                            err(format!(
                                "<disable_collisions> at line {line} lacks `{name}`"
                            ))
                        })
                    };
                    out.disabled.push(DisabledPair {
                        link1: attr("link1")?,
                        link2: attr("link2")?,
                        reason: node.attribute("reason").unwrap_or("").to_owned(),
                    });
                }
                "group" => {
                    let name = node.attribute("name").unwrap_or("").to_owned();
                    for chain in node.children().filter(|c| c.has_tag_name("chain")) {
                        let (Some(base), Some(tip)) =
                            (chain.attribute("base_link"), chain.attribute("tip_link"))
                        else {
                            return Err(err(format!(
                                "<chain> of group `{name}` at line {line} needs base_link and tip_link"
                            )));
                        };
                        out.chains.push(ChainGroup {
                            name: name.clone(),
                            base: base.to_owned(),
                            tip: tip.to_owned(),
                        });
                    }
                }
                _ => {}
            }
        }
        Ok(out)
    }

    /// Reads and parses an SRDF file.
    pub fn read(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|source| CoreError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path)
    }

    /// The chain group of this name, if any.
    pub fn chain(&self, name: &str) -> Option<&ChainGroup> {
        self.chains.iter().find(|c| c.name == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_pairs_and_chains() {
        let text = r#"<robot name="r">
            <group name="left_arm"><chain base_link="a" tip_link="b"/></group>
            <disable_collisions link1="a" link2="b" reason="Adjacent"/>
        </robot>"#;
        let s = Srdf::parse(text, Path::new("x.srdf")).unwrap();
        assert_eq!(s.disabled.len(), 1);
        assert_eq!(s.chain("left_arm").unwrap().tip, "b");
    }

    #[test]
    fn missing_attribute_names_the_element() {
        let text = r#"<robot name="r"><disable_collisions link1="a"/></robot>"#;
        let e = Srdf::parse(text, Path::new("x.srdf"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("link2") && e.contains("x.srdf"), "{e}");
    }
}
