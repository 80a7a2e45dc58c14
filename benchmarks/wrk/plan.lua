wrk.method = "POST"
wrk.headers["Content-Type"] = "application/json"
counter = 0
request = function()
  counter = counter + 1
  local body = string.format('{"domain":"prisoner_escape","start":[2300,%d],"hideouts":[[323,1623],[376,1190],[909,510]],"num_samples":50,"seed":%d}', 2150 + (counter % 50), counter)
  return wrk.format(nil, "/v1/plan", nil, body)
end
