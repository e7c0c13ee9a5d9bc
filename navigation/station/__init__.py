"""The live navigation station (issue 15): tracking loop → WebSocket → a page in the browser.

``schema`` (the messages), ``state`` (one frame: poses → guidance → the banner of
:mod:`navigation.guidance.banner`, marker status), ``scene`` (the
heavy static data: CT slices, bone surface, plan), ``server`` (aiohttp: the page, the
WebSocket, the tracking thread).  The page is ``static/`` (HTML, JS, the vendored three.js).
Product code: it never imports a simulator; ``dentnav navigate`` injects the source.
"""
