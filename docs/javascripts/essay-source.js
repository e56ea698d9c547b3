// The essay page shows each formula beside the code that computes it: open the source listings that
// mkdocstrings folds away, on those pages only (the API reference keeps them folded). A listing that answers an
// exercise has the class "solution" instead (docs_hooks/solutions.py) and stays folded.
document$.subscribe(() => {
  if (!document.querySelector("#the-essay-in-code, #the-essay-in-code-baselines-and-silent-errors")) return;
  document.querySelectorAll("details.mkdocstrings-source").forEach((listing) => { listing.open = true; });
});
