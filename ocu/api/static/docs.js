/* The API docs (Swagger UI, vendored: no CDN, works without internet, no script from another
 * origin next to the page's session). Try-it-out requests need the token: "Authorize" takes it
 * for this tab only (not persisted). */
"use strict";
window.ui = SwaggerUIBundle({
  url: "/openapi.json",
  dom_id: "#swagger-ui",
  deepLinking: true,
  persistAuthorization: false,
  validatorUrl: null,  // its default sends the schema's URL to validator.swagger.io
  presets: [SwaggerUIBundle.presets.apis],
  layout: "BaseLayout",
});
