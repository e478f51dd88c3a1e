//! Markdown pieces of the report: tables and number formats.

/// A Markdown table.
pub fn table(header: &[&str], rows: &[Vec<String>]) -> String {
    let mut s = format!("| {} |\n|", header.join(" | "));
    for _ in header {
        s.push_str("---|");
    }
    s.push('\n');
    for r in rows {
        s.push_str(&format!("| {} |\n", r.join(" | ")));
    }
    s
}

/// A number with four decimals, or `-` when absent.
pub fn num(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_string(), |v| format!("{v:.4}"))
}

/// An image with a link to its SVG twin.
pub fn figure(alt: &str, plot: &crate::plot::Plot) -> String {
    format!(
        "![{alt}]({png})\n\n[SVG]({svg})\n",
        png = plot.png,
        svg = plot.svg
    )
}
