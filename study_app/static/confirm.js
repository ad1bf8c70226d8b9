// A form with data-confirm="question" asks before it is sent (in place of an inline onsubmit
// handler, which the Content-Security-Policy forbids).
document.addEventListener("submit", (event) => {
  const question = event.target instanceof HTMLFormElement ? event.target.dataset.confirm : undefined;
  if (question && !window.confirm(question)) event.preventDefault();
});
