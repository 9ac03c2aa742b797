// Renders the $...$ and $$...$$ maths that pymdownx.arithmatex (generic mode) leaves in
// `.arithmatex` spans and divs, with the KaTeX copy vendored next to this file (no CDN).
document$.subscribe(({ body }) => {
  renderMathInElement(body, {
    delimiters: [
      { left: "$$", right: "$$", display: true },
      { left: "$", right: "$", display: false },
      { left: "\\(", right: "\\)", display: false },
      { left: "\\[", right: "\\]", display: true },
    ],
  });
});
